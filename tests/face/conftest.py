"""Fixtures for the face-engine tests: real public-domain portraits that ship inside PyPI
packages (scikit-image's astronaut.png — Eileen Collins, NASA; matplotlib's
grace_hopper.jpg — US Navy), synthetic faces, and one headless GL context."""

from __future__ import annotations

from collections.abc import Iterator

import moderngl
import pytest
from PIL import Image
from portraits import (
    ASTRONAUT,
    ASTRONAUT_NOSE,
    ASTRONAUT_PUPILS,
    HOPPER,
    HOPPER_NOSE,
    HOPPER_PUPILS,
)

from mien_face.bundle import Bundle, make_bundle
from mien_face.images import load_image
from mien_face.render.context import create_context
from mien_face.synthetic import make_face


@pytest.fixture(scope="session")
def astronaut_photo() -> Image.Image:
    return load_image(ASTRONAUT)


@pytest.fixture(scope="session")
def astronaut(astronaut_photo: Image.Image) -> Bundle:
    return make_bundle(astronaut_photo, ASTRONAUT_PUPILS, nose=ASTRONAUT_NOSE, name="astronaut")


@pytest.fixture(scope="session")
def hopper() -> Bundle:
    return make_bundle(load_image(HOPPER), HOPPER_PUPILS, nose=HOPPER_NOSE, name="hopper")


@pytest.fixture(scope="session")
def synthetic() -> Bundle:
    im, pupils, nose = make_face(3)
    closed, _, _ = make_face(3, closed=True)
    return make_bundle(im, pupils, nose=nose, eyes_closed=closed, name="synthetic-3")


@pytest.fixture(scope="session")
def gl() -> Iterator[moderngl.Context]:
    ctx = create_context()
    yield ctx
    ctx.release()
