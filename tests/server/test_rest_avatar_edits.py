"""Changing an avatar after it is made: its UV set (validated, owner only) and its
eyes-closed / mask / wrinkle images (texture size, owner only), with the layers cut by a
mask rebuilt; and the content-addressed asset route with its caching headers."""

from __future__ import annotations

import copy
import io
from typing import TYPE_CHECKING, Any

import httpx
import numpy as np
import pytest
from PIL import Image
from test_rest_avatars import bundle_files, png_bytes, refused

if TYPE_CHECKING:
    from conftest import LiveServer


def make_avatar(client: httpx.Client, files: dict[str, bytes]) -> dict[str, Any]:
    r = client.post("/api/avatars/bundle", files=bundle_files(files))
    assert r.status_code == 201, r.text
    body = dict(r.json())
    body["auth"] = {"Authorization": f"Bearer {body['owner_token']}"}
    return body


@pytest.fixture
def avatar(client: httpx.Client, astronaut_bundle: dict[str, bytes]) -> dict[str, Any]:
    """A fresh avatar for a test that changes it."""
    return make_avatar(client, astronaut_bundle)


@pytest.fixture(scope="module")
def kept(live_server: LiveServer, astronaut_bundle: dict[str, bytes]) -> dict[str, Any]:
    """One avatar for the tests that must leave it unchanged."""
    with live_server.client() as c:
        return make_avatar(c, astronaut_bundle)


def image(client: httpx.Client, url: str) -> Image.Image:
    return Image.open(io.BytesIO(client.get(url).content))


def test_get_and_put_uvset(client: httpx.Client, avatar: dict[str, Any]) -> None:
    url = f"/api/avatars/{avatar['id']}/uvset"
    uv = client.get(url).json()
    assert uv["format"] == "mien-uvset" and uv["vertex_count"] == 138
    moved = copy.deepcopy(uv)
    moved["uv"][0] = [0.5, 0.5]
    r = client.put(url, json=moved, headers=avatar["auth"])
    assert r.status_code == 200, r.text
    assert client.get(url).json()["uv"][0] == [0.5, 0.5]
    now = client.get(f"/api/avatars/{avatar['id']}").json()
    assert now["assets"]["uvset.json"] != avatar["assets"]["uvset.json"]
    assert client.get(now["assets"]["uvset.json"]).json()["uv"][0] == [0.5, 0.5]
    # avatar.json is recomposed: it lists the new uvset.json's hash.
    meta = client.get(now["assets"]["avatar.json"]).json()
    assert now["assets"]["uvset.json"].endswith(meta["files"]["uvset.json"])


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda uv: uv.update(format="nope"), "format"),
        (lambda uv: uv["uv"].pop(), "138"),
        (lambda uv: uv["uv"].__setitem__(3, [1.5, 0.2]), "uv[3]"),
        (lambda uv: uv.update(ipd_uv=[0.0, 0.0]), "ipd_uv"),
        (lambda uv: uv.update(mesh="other"), "mesh"),
    ],
)
def test_bad_uvset_refused_and_nothing_changed(
    client: httpx.Client, kept: dict[str, Any], live_server: LiveServer, change: Any, needle: str
) -> None:
    url = f"/api/avatars/{kept['id']}/uvset"
    good = client.get(url).json()
    bad = copy.deepcopy(good)
    change(bad)
    before = live_server.counts()
    err = refused(client.put(url, json=bad, headers=kept["auth"]), 422, "bad_uvset")
    assert needle in err["message"]
    assert client.get(url).json() == good
    assert live_server.counts() == before


def test_uvset_needs_owner(client: httpx.Client, kept: dict[str, Any]) -> None:
    url = f"/api/avatars/{kept['id']}/uvset"
    uv = client.get(url).json()
    refused(client.put(url, json=uv), 401, "owner_token_required")
    refused(client.put(url, json=uv, headers={"Authorization": "Bearer x"}), 401, "bad_owner_token")
    unknown = {"Authorization": "Bearer " + "A" * 32}  # an owner token's form, no avatar's
    refused(client.put(url, json=uv, headers=unknown), 403, "not_owner")
    # another avatar's id: its token is not that avatar's (whether or not it exists)
    refused(client.put("/api/avatars/none/uvset", json=uv, headers=kept["auth"]), 403, "not_owner")


def test_replace_pupil_mask_rebuilds_pupil_layers(
    client: httpx.Client, avatar: dict[str, Any]
) -> None:
    w, h = avatar["texture_size"]
    mask = Image.new("L", (w, h), 0)
    mask.paste(255, (100, 100, 140, 140))
    buf = io.BytesIO()
    mask.save(buf, format="PNG")
    r = client.put(
        f"/api/avatars/{avatar['id']}/images/pupil_mask",
        headers=avatar["auth"],
        files={"file": ("m.png", buf.getvalue(), "image/png")},
    )
    assert r.status_code == 200, r.text
    new = r.json()["assets"]
    for name in ("pupil_mask.png", "pupil.png", "eyeball.png"):
        assert new[name] != avatar["assets"][name], name
    for name in ("texture.png", "closed.png", "hole_mask.png", "uvset.json"):
        assert new[name] == avatar["assets"][name], name
    alpha = np.asarray(image(client, new["pupil.png"]).getchannel("A"))
    assert alpha[120, 120] == 255 and alpha[10, 10] == 0


def test_replace_hole_mask_recuts_face_layer(client: httpx.Client, avatar: dict[str, Any]) -> None:
    size = tuple(avatar["texture_size"])
    r = client.put(
        f"/api/avatars/{avatar['id']}/images/hole_mask",
        headers=avatar["auth"],
        files={"file": ("m.png", png_bytes(size, "L", 0), "image/png")},
    )
    assert r.status_code == 200, r.text
    texture = image(client, r.json()["assets"]["texture.png"])
    assert np.asarray(texture.getchannel("A")).min() == 255  # no holes any more


def test_add_wrinkles_and_replace_closed(client: httpx.Client, avatar: dict[str, Any]) -> None:
    size = tuple(avatar["texture_size"])
    base = f"/api/avatars/{avatar['id']}/images"
    r = client.put(
        f"{base}/wrinkles",
        headers=avatar["auth"],
        files={"file": ("w.png", png_bytes(size, "RGBA", (1, 2, 3, 4)), "image/png")},
    )
    assert r.status_code == 200 and "wrinkles.png" in r.json()["assets"]
    buf = io.BytesIO()
    Image.new("RGB", size, (200, 150, 120)).save(buf, format="JPEG")
    r = client.put(
        f"{base}/closed",
        headers=avatar["auth"],
        files={"file": ("c.jpg", buf.getvalue(), "image/jpeg")},
    )
    assert r.status_code == 200
    assert image(client, r.json()["assets"]["closed.png"]).format == "PNG"


@pytest.mark.parametrize(
    ("name", "data", "status", "code"),
    [
        ("pupil_mask", png_bytes((10, 10)), 422, "size_mismatch"),
        ("closed", b"GIF89a", 422, "not_an_image"),
        ("texture", png_bytes((10, 10)), 422, "invalid_request"),
    ],
)
def test_bad_image_replacement_refused(
    client: httpx.Client,
    kept: dict[str, Any],
    live_server: LiveServer,
    name: str,
    data: bytes,
    status: int,
    code: str,
) -> None:
    before = live_server.counts()
    r = client.put(
        f"/api/avatars/{kept['id']}/images/{name}",
        headers=kept["auth"],
        files={"file": ("x.png", data, "image/png")},
    )
    refused(r, status, code)
    assert client.get(f"/api/avatars/{kept['id']}").json()["assets"] == kept["assets"]
    assert live_server.counts() == before


def test_image_replacement_needs_owner(client: httpx.Client, kept: dict[str, Any]) -> None:
    size = tuple(kept["texture_size"])
    r = client.put(
        f"/api/avatars/{kept['id']}/images/hole_mask",
        files={"file": ("m.png", png_bytes(size), "image/png")},
    )
    refused(r, 401)


def test_assets_are_immutable_and_revalidate(client: httpx.Client, kept: dict[str, Any]) -> None:
    url = kept["assets"]["texture.png"]
    r = client.get(url)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
    etag = r.headers["etag"]
    assert etag == f'"{url.rsplit("/", 1)[1]}"'
    r304 = client.get(url, headers={"If-None-Match": etag})
    assert r304.status_code == 304 and r304.content == b""
    assert r304.headers["etag"] == etag
    assert client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200
    assert client.get(kept["assets"]["uvset.json"]).headers["content-type"] == ("application/json")
    refused(client.get("/assets/" + "0" * 64), 404, "not_found")
    refused(client.get("/assets/not-a-hash"), 422, "invalid_request")
