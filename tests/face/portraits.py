"""Real public-domain portraits that ship inside PyPI packages, with their landmarks
(measured by eye on the images): scikit-image's astronaut.png (Eileen Collins, NASA) and
matplotlib's grace_hopper.jpg (US Navy)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import skimage

ASTRONAUT = Path(skimage.__file__).parent / "data" / "astronaut.png"
ASTRONAUT_PUPILS = (203.0, 100.6, 246.0, 103.6)
ASTRONAUT_NOSE = (224.0, 126.0)
HOPPER = Path(matplotlib.__file__).parent / "mpl-data" / "sample_data" / "grace_hopper.jpg"
HOPPER_PUPILS = (222.5, 190.0, 302.5, 187.0)
HOPPER_NOSE = (265.0, 242.5)
