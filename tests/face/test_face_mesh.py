"""The generic mesh: the method's counts, strips, groups, 3-D shape, and the JSON file
every client loads staying identical to the generator."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np

from mien_face import meshgen
from mien_face.mesh import default_mesh
from mien_protocol.data import face_dir


def test_counts_are_the_methods() -> None:
    m = default_mesh()
    assert m.vertex_count == 138
    assert m.triangles.shape == (238, 3)
    assert len(m.control_points) == 18
    assert len(set(m.control_points.values())) == 18


def test_json_file_is_what_the_generator_builds() -> None:
    on_disk = json.loads((face_dir() / "mesh.json").read_text())
    assert on_disk == json.loads(meshgen.dumps(meshgen.build()))


def test_mesh_is_one_disc_of_front_facing_triangles() -> None:
    m = default_mesh()
    edges: Counter[tuple[int, int]] = Counter()
    for a, b, c in m.triangles.tolist():
        for e in ((a, b), (b, c), (c, a)):
            edges[(min(e), max(e))] += 1
    assert max(edges.values()) == 2  # manifold
    assert sum(1 for n in edges.values() if n == 1) == 36  # one outline of 36 edges
    p = m.vertices[m.triangles]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    assert (cross > 1e-6).all(), "every triangle counter-clockwise and not degenerate"
    assert set(np.unique(m.triangles)) == set(range(138)), "no unused vertex"


def test_strips_are_horizontal_bands_top_to_bottom() -> None:
    m = default_mesh()
    assert list(m.strips) == ["forehead", "brows", "eyes", "nose_cheeks", "mouth", "chin"]
    seen = np.concatenate(list(m.strips.values()))
    assert sorted(seen.tolist()) == list(range(138)), "strips partition the vertices"
    mean_y = [m.vertices[idx, 1].mean() for idx in m.strips.values()]
    assert mean_y == sorted(mean_y, reverse=True)


def test_feature_groups_sit_around_their_features() -> None:
    m = default_mesh()
    for side, sign in (("L", 1), ("R", -1)):
        for group in (
            "brow_inner",
            "brow_middle",
            "brow_outer",
            "upper_lid",
            "lower_lid",
            "eye_corners",
            "mouth_corner",
            "cheek",
        ):
            idx, w = m.groups[f"{group}_{side}"]
            assert (np.sign(m.vertices[idx, 0]) == sign).all(), f"{group}_{side} on its side"
            assert (w > 0).all() and (w <= 1).all()
    brow = m.vertices[m.control_points["brow_middle_L"]]
    lid = m.vertices[m.control_points["upper_lid_L"]]
    low = m.vertices[m.control_points["lower_lid_L"]]
    mouth = m.vertices[m.control_points["mouth_corner_L"]]
    assert brow[1] > lid[1] > 0 > low[1] > mouth[1]
    assert abs(lid[0] - 0.5) < 1e-9, "upper lid centre above the pupil"


def test_shape_nose_protrudes_sockets_recede_cheeks_round() -> None:
    m = default_mesh()
    v = m.vertices
    assert int(np.argmax(v[:, 2])) == m.nose_tip
    lid = v[m.control_points["upper_lid_L"]]
    brow = v[m.control_points["brow_middle_L"]]
    cheek = v[m.groups["cheek_L"][0][0]]
    assert lid[2] < brow[2] - 0.03 and lid[2] < cheek[2] - 0.03, "eye socket recedes"
    cheek_row = v[m.rows["cheek"]]
    z_by_x = cheek_row[np.argsort(np.abs(cheek_row[:, 0]))][:, 2]
    assert z_by_x[-1] < z_by_x[2], "cheeks curve back toward the outline"
