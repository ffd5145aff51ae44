"""UV sets are versioned JSON, validated with errors that name the problem."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from mien_face.errors import UVSetError
from mien_face.uvset import UVSet


def good() -> dict[str, Any]:
    return UVSet.default().to_json()


def test_round_trip() -> None:
    uv = UVSet.default().shift_all([0.01, 0.02]).nudge([5, 6], [0.001, 0.0]).clamped()
    back = UVSet.from_json(json.loads(json.dumps(uv.to_json())))
    assert abs(back.uv - uv.uv).max() < 1e-6
    assert [s["op"] for s in back.steps][:2] == ["shift_all", "nudge"]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["uv"].pop(), "137 coordinates; the mesh has 138"),
        (lambda d: d["uv"].append([0.5, 0.5]), "139 coordinates"),
        (lambda d: d["uv"].__setitem__(7, [math.nan, 0.5]), r"uv\[7\].*not finite"),
        (lambda d: d["uv"].__setitem__(3, [1.5, 0.5]), r"uv\[3\].*outside the texture"),
        (lambda d: d["uv"].__setitem__(2, ["a", 0.5]), r"uv\[2\] must be a pair of numbers"),
        (lambda d: d.__setitem__("version", 9), "unsupported UV set version 9"),
        (lambda d: d.__setitem__("format", "x"), "not a UV set"),
        (lambda d: d.__setitem__("mesh", "other"), "for mesh 'other'"),
        (lambda d: d.__setitem__("ipd_uv", [0.0, 0.3]), "implausible"),
    ],
)
def test_invalid_uv_sets_are_refused_with_a_reason(mutate: Any, message: str) -> None:
    d = good()
    mutate(d)
    with pytest.raises(UVSetError, match=message):
        UVSet.from_json(d)


def test_nan_in_json_text_is_refused() -> None:
    d = good()
    d["uv"][0] = [0.25, 0.25]
    text = json.dumps(d).replace("0.25", "NaN", 1)
    with pytest.raises(UVSetError, match="not finite"):
        UVSet.from_json(json.loads(text))
