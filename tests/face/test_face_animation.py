"""Animation: the closed form gives the same face at any frame rate, converges to the
target, evaluates identically one avatar at a time and vectorised, and matches the golden
vectors the JavaScript client is tested against."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mien_face import vectors
from mien_face.animation import Evaluator, advance, rates, state
from mien_face.expressions import default_library
from mien_face.mesh import default_mesh
from mien_protocol.data import vectors_dir


def run(dts: list[float], start: np.ndarray, target: np.ndarray, speed: float) -> np.ndarray:
    r = rates(default_library())
    cur = start[None]
    for dt in dts:
        cur = advance(cur, target[None], dt, r, np.array([speed]))
    return cur[0]


def test_same_state_at_any_frame_rate() -> None:
    lib = default_library()
    start = state(lib, expressions={"anger": 1.0}, gaze=(-1.0, 0.5), head=(20.0, 0.0, 0.0))
    target = state(
        lib,
        expressions={"happy": 0.8, "surprise": 0.3},
        eyes=(1.0, 0.0),
        gaze=(0.7, -0.2),
        head=(-15.0, 5.0, 3.0),
        wrinkle=0.5,
    )
    rng = np.random.default_rng(1)
    ragged = rng.uniform(0.001, 0.05, 40)
    ragged = list(ragged * (0.75 / ragged.sum()))
    at60 = run([1 / 60] * 45, start, target, 6.0)
    at30 = run([1 / 30] * 22 + [0.75 - 22 / 30], start, target, 6.0)
    once = run([0.75], start, target, 6.0)
    odd = run(ragged, start, target, 6.0)
    for other in (at30, once, odd):
        np.testing.assert_allclose(other, at60, atol=1e-12)


def test_approaches_and_settles_on_the_target() -> None:
    lib = default_library()
    target = state(lib, expressions={"fear": 1.0}, gaze=(1.0, 1.0))
    near = run([0.5], state(lib), target, 12.0)
    assert np.abs(near - target).max() < 0.01
    half = run([np.log(2) / lib.rates["expression"]], state(lib), target, 12.0)
    assert half[lib.id_of("fear")] == pytest.approx(0.5)


def test_gaze_moves_at_the_targets_speed() -> None:
    lib = default_library()
    e = lib.count
    target = state(lib, gaze=(1.0, 0.0))
    slow = run([0.1], state(lib), target, 2.0)[e + 2]
    fast = run([0.1], state(lib), target, 20.0)[e + 2]
    assert slow == pytest.approx(1 - np.exp(-0.2)) and fast == pytest.approx(1 - np.exp(-2.0))


def test_vectorised_evaluation_equals_one_at_a_time() -> None:
    lib, m = default_library(), default_mesh()
    ev = Evaluator(lib)
    rng = np.random.default_rng(5)
    n = 64
    states = np.stack(
        [
            state(
                lib,
                expressions={
                    lib.names[k]: float(rng.uniform()) for k in rng.choice(8, 3, replace=False)
                },
                eyes=tuple(rng.uniform(0, 1, 2)),
                gaze=tuple(rng.uniform(-1, 1, 2)),
            )
            for _ in range(n)
        ]
    )
    base = m.uv_default[None] + rng.normal(0, 0.003, (n, m.vertex_count, 2))
    ipd = rng.uniform(0.3, 0.5, (n, 2))
    batch = ev.evaluate(states, base, ipd)
    for i in range(0, n, 9):
        one = ev.evaluate(states[i : i + 1], base[i], ipd[i])
        np.testing.assert_allclose(batch.uv[i], one.uv[0], atol=1e-12)
        np.testing.assert_allclose(batch.pupil_offset[i], one.pupil_offset[0], atol=1e-12)
    f32 = ev.evaluate(states, base, ipd, dtype=np.float32)
    assert f32.uv.dtype == np.float32
    np.testing.assert_allclose(f32.uv, batch.uv, atol=1e-5)


def test_blink_crossfades_each_eye_on_its_own() -> None:
    lib = default_library()
    ev = Evaluator(lib)
    m = default_mesh()
    g = ev.evaluate(state(lib, eyes=(1.0, 0.0))[None], m.uv_default, m.ipd_uv_default)
    assert g.closed[0].tolist() == [1.0, 0.0]
    lid_l, lid_r = m.control_points["upper_lid_L"], m.control_points["upper_lid_R"]
    assert g.uv[0, lid_l, 1] < m.uv_default[lid_l, 1], "closing lid samples skin above"
    assert g.uv[0, lid_r].tolist() == m.uv_default[lid_r].tolist()


def test_golden_vectors_match_the_engine() -> None:
    on_disk = json.loads((vectors_dir() / "animation.json").read_text())
    fresh = vectors.build()
    assert on_disk["library_version"] == fresh["library_version"]
    for a, b in zip(on_disk["cases"], fresh["cases"], strict=True):
        for ea, eb in zip(a["expect"], b["expect"], strict=True):
            for key in ("state", "uv", "pupil_offset", "closed", "head"):
                np.testing.assert_allclose(ea[key], eb[key], atol=1e-9)
