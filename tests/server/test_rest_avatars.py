"""REST avatars against a real uvicorn: create from a photo (PNG and JPEG) and from a
bundle, list, get, delete; every refusal a 4xx with a reason, and nothing stored."""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import numpy as np
import pytest
import skimage
from PIL import Image
from png_samples import oversized_header

if TYPE_CHECKING:  # conftest is not importable by name (tests/face has one too)
    from conftest import LiveServer, Portrait

BUNDLE_FILES = {
    "texture.png",
    "closed.png",
    "pupil.png",
    "eyeball.png",
    "pupil_mask.png",
    "hole_mask.png",
    "wrinkles.png",  # synthesised skin folds (mien_face.wrinkles)
    "backdrop.png",  # the photo around the face (mien_face.backdrop)
    "uvset.json",
    "avatar.json",
}


def png_bytes(size: tuple[int, int], mode: str = "L", colour: Any = 0) -> bytes:
    buf = io.BytesIO()
    Image.new(mode, size, colour).save(buf, format="PNG")
    return buf.getvalue()


def create(client: httpx.Client, p: Portrait, **data: str) -> httpx.Response:
    form = {"pupils": p.pupils_text, "nose": p.nose_text, **data}
    ext = "png" if p.media_type == "image/png" else "jpg"
    return client.post(
        "/api/avatars", data=form, files={"photo": (f"face.{ext}", p.data, p.media_type)}
    )


def bundle_files(files: dict[str, bytes]) -> list[tuple[str, tuple[str, bytes, str]]]:
    return [("files", (name, data, "application/octet-stream")) for name, data in files.items()]


def refused(r: httpx.Response, status: int, code: str | None = None) -> dict[str, Any]:
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["message"]
    if code is not None:
        assert err["code"] == code, err
    return dict(err)


@pytest.fixture(scope="module")
def astro(live_server: LiveServer, astronaut: Portrait) -> dict[str, Any]:
    with live_server.client() as c:
        r = create(c, astronaut, name="Eileen")
    assert r.status_code == 201, r.text
    return dict(r.json())


@pytest.fixture
def unchanged(live_server: LiveServer) -> Iterator[None]:
    """Asserts that the test stored nothing (rows and blobs counted in the file)."""
    before = live_server.counts()
    yield
    assert live_server.counts() == before


def test_create_from_png_photo(astro: dict[str, Any], client: httpx.Client) -> None:
    assert astro["name"] == "Eileen"
    assert set(astro["assets"]) == BUNDLE_FILES
    assert astro["texture_size"] == [512, 640]
    assert astro["source"]["photo_size"] == [512, 512]
    token = astro["owner_token"]
    assert len(token) >= 24
    # Every asset is served under its own hash.
    for name, url in astro["assets"].items():
        r = client.get(url)
        assert r.status_code == 200, name
        assert url == f"/assets/{hashlib.sha256(r.content).hexdigest()}"
    meta = client.get(astro["assets"]["avatar.json"]).json()
    assert meta["format"] == "mien-avatar" and meta["name"] == "Eileen"
    assert set(meta["files"]) == BUNDLE_FILES - {"avatar.json"}


def test_owner_token_is_shown_once(astro: dict[str, Any], client: httpx.Client) -> None:
    got = client.get(f"/api/avatars/{astro['id']}").json()
    assert "owner_token" not in got
    assert astro["owner_token"] not in json.dumps(client.get("/api/avatars").json())
    assert got["assets"] == astro["assets"]


def test_create_from_jpeg_with_given_images(
    client: httpx.Client, hopper: Portrait, live_server: LiveServer
) -> None:
    before = live_server.counts()
    size = hopper.size
    r = client.post(
        "/api/avatars",
        data={"pupils": hopper.pupils_text, "nose": hopper.nose_text, "name": "Grace"},
        files={
            "photo": ("g.jpg", hopper.data, "image/jpeg"),
            "wrinkles": ("w.png", png_bytes(size, "RGBA", (90, 60, 50, 40)), "image/png"),
            "hole_mask": ("h.png", png_bytes(size, "L", 0), "image/png"),
        },
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert "wrinkles.png" in body["assets"]
    assert body["source"]["hole_mask"] == "given"
    after = live_server.counts()
    assert after["avatars"] == before["avatars"] + 1
    assert after["avatar_files"] == before["avatar_files"] + len(BUNDLE_FILES)


def test_list_and_get(astro: dict[str, Any], client: httpx.Client) -> None:
    listed = client.get("/api/avatars").json()["avatars"]
    assert astro["id"] in [a["id"] for a in listed]
    assert client.get("/api/avatars", params={"limit": 1}).json()["avatars"].__len__() == 1
    refused(client.get("/api/avatars/nope"), 404, "not_found")
    refused(client.get("/api/avatars", params={"limit": 0}), 422, "invalid_request")


def test_create_from_bundle(
    client: httpx.Client, astronaut_bundle: dict[str, bytes], live_server: LiveServer
) -> None:
    r = client.post(
        "/api/avatars/bundle", files=bundle_files(astronaut_bundle), data={"name": "from-bundle"}
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["name"] == "from-bundle" and set(body["assets"]) == BUNDLE_FILES
    # Same pixels as the fit that wrote the bundle: the images are stored verbatim.
    for name in ("texture.png", "pupil_mask.png"):
        sha = hashlib.sha256(astronaut_bundle[name]).hexdigest()
        assert body["assets"][name] == f"/assets/{sha}"


@pytest.mark.usefixtures("unchanged")
@pytest.mark.parametrize(
    ("drop", "add", "code"),
    [
        ("hole_mask.png", None, "bad_bundle"),
        (None, ("notes.txt", b"hello"), "bad_bundle"),
        (None, ("uvset.json", b'{"format": "mien-uvset"}'), "bad_uvset"),
        (None, ("pupil_mask.png", png_bytes((10, 10))), "size_mismatch"),
        (None, ("texture.png", b"GIF89a...."), "not_an_image"),
    ],
)
def test_bad_bundle_refused(
    client: httpx.Client,
    astronaut_bundle: dict[str, bytes],
    drop: str | None,
    add: tuple[str, bytes] | None,
    code: str,
) -> None:
    files = dict(astronaut_bundle)
    if drop:
        del files[drop]
    if add:
        files[add[0]] = add[1]
    refused(client.post("/api/avatars/bundle", files=bundle_files(files)), 422, code)


def gif_bytes() -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (64, 64)).save(buf, format="GIF")
    return buf.getvalue()


@pytest.mark.usefixtures("unchanged")
@pytest.mark.parametrize(
    ("photo", "form", "code"),
    [
        (b"not an image at all", {}, "not_an_image"),
        ("gif", {}, "not_an_image"),
        ("truncated", {}, "corrupt_image"),
        ("bomb", {}, "decompression_bomb"),
        ("huge", {}, "too_many_pixels"),
        (None, {"pupils": "1,2,3"}, "bad_pupils"),
        (None, {"pupils": "a,b,c,d"}, "bad_pupils"),
        (None, {"pupils": "1,2,3,nan"}, "bad_pupils"),
        (None, {"pupils": "5000,100,5040,100"}, None),
        (None, {"nose": "1"}, "bad_nose"),
        (None, {"nose": "9999,9999"}, "bad_nose"),
    ],
)
def test_bad_photo_upload_refused(
    client: httpx.Client, astronaut: Portrait, photo: Any, form: dict[str, str], code: str | None
) -> None:
    data = {"pupils": astronaut.pupils_text, "nose": astronaut.nose_text, **form}
    if photo is None:
        photo = astronaut.data
    elif photo == "gif":
        photo = gif_bytes()
    elif photo == "truncated":
        photo = astronaut.data[: len(astronaut.data) // 3]
    elif photo == "bomb":
        photo = oversized_header()
    elif photo == "huge":
        photo = png_bytes((4097, 4097))
    r = client.post("/api/avatars", data=data, files={"photo": ("p.png", photo, "image/png")})
    refused(r, 422, code)


@pytest.mark.usefixtures("unchanged")
def test_mask_of_another_size_refused(client: httpx.Client, astronaut: Portrait) -> None:
    r = client.post(
        "/api/avatars",
        data={"pupils": astronaut.pupils_text},
        files={
            "photo": ("p.png", astronaut.data, "image/png"),
            "pupil_mask": ("m.png", png_bytes((100, 100)), "image/png"),
        },
    )
    err = refused(r, 422)
    assert "100" in err["message"] and "512" in err["message"]


@pytest.mark.usefixtures("unchanged")
def test_mouth_open_photo_of_another_size_refused(
    client: httpx.Client, astronaut: Portrait
) -> None:
    r = client.post(
        "/api/avatars",
        data={"pupils": astronaut.pupils_text},
        files={
            "photo": ("p.png", astronaut.data, "image/png"),
            "mouth_open": ("o.png", png_bytes((300, 200)), "image/png"),
        },
    )
    err = refused(r, 422, "size_mismatch")
    assert "mouth-open photo is 300×200" in err["message"]


def test_create_with_a_mouth_open_photo_keeps_it(client: httpx.Client, astronaut: Portrait) -> None:
    r = client.post(
        "/api/avatars",
        data={"pupils": astronaut.pupils_text, "nose": astronaut.nose_text, "name": "open"},
        files={
            "photo": ("p.png", astronaut.data, "image/png"),
            "mouth_open": ("o.png", astronaut.data, "image/png"),
        },
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["source"]["mouth_open"] == "given"
    assert "mouth_open.png" in body["assets"]
    png = client.get(body["assets"]["mouth_open.png"])
    assert png.status_code == 200 and Image.open(io.BytesIO(png.content)).mode == "RGB"


@pytest.mark.usefixtures("unchanged")
def test_missing_photo_refused(client: httpx.Client, astronaut: Portrait) -> None:
    r = client.post("/api/avatars", data={"pupils": astronaut.pupils_text})
    assert "photo" in refused(r, 422, "invalid_request")["message"]


def test_create_without_pupils_finds_the_face(
    client: httpx.Client, hopper: Portrait, live_server: LiveServer
) -> None:
    before = live_server.counts()
    r = client.post(
        "/api/avatars",
        data={"name": "Grace found"},
        files={"photo": ("g.jpg", hopper.data, "image/jpeg")},
    )
    assert r.status_code == 201, r.text
    got = r.json()
    assert got["source"]["landmarks"] == "found"
    # The found pupils lie within a few pixels of the ones marked by eye.
    found = sorted(got["source"]["pupils_px"])
    marked = sorted(np.asarray(hopper.pupils).reshape(2, 2).tolist())
    assert np.abs(np.asarray(found) - np.asarray(marked)).max() < 5
    uvset = client.get(f"/api/avatars/{got['id']}/uvset").json()
    assert [s["op"] for s in uvset["steps"]][:2] == ["shift_all", "shift_strip"]
    assert live_server.counts() != before


def _two_faces(p: Portrait) -> bytes:
    face = Image.open(io.BytesIO(p.data)).convert("RGB")
    two = Image.new("RGB", (face.width * 2, face.height))
    two.paste(face, (0, 0))
    two.paste(face, (face.width, 0))
    buf = io.BytesIO()
    two.save(buf, format="PNG")
    return buf.getvalue()


@pytest.mark.usefixtures("unchanged")
@pytest.mark.parametrize(
    ("photo", "code", "words"),
    [
        ("blank", "no_face", "found no face"),
        ("two", "many_faces", "found 2 faces; crop the photo to one"),
        ("tiny", "face_too_small", "too small"),
        ("turned", "face_turned", "turned about"),
    ],
)
def test_photo_without_one_usable_face_refused(
    client: httpx.Client, astronaut: Portrait, photo: str, code: str, words: str
) -> None:
    if photo == "blank":
        data = png_bytes((320, 320), "RGB", (190, 170, 150))
    elif photo == "two":
        data = _two_faces(astronaut)
    else:
        if photo == "tiny":
            im = Image.open(io.BytesIO(astronaut.data)).convert("RGB").resize((200, 200))
        else:  # a three-quarter view from scikit-image's LFW subset, framed
            faces = np.load(Path(skimage.__file__).parent / "data" / "lfw_subset.npy")
            face = Image.fromarray((faces[47] * 255).astype(np.uint8)).resize((200, 200))
            im = Image.new("RGB", (300, 300), (128, 128, 128))
            im.paste(face.convert("RGB"), (50, 50))
        buf = io.BytesIO()
        im.save(buf, format="PNG")
        data = buf.getvalue()
    r = client.post("/api/avatars", files={"photo": ("p.png", data, "image/png")})
    assert words in refused(r, 422, code)["message"]


@pytest.mark.usefixtures("unchanged")
def test_upload_over_the_cap_refused_from_content_length(
    client: httpx.Client, live_server: LiveServer, astronaut: Portrait
) -> None:
    cap = live_server.settings.max_upload_bytes
    big = astronaut.data + b"\x00" * (cap + 1024 - len(astronaut.data))
    r = client.post(
        "/api/avatars",
        data={"pupils": astronaut.pupils_text},
        files={"photo": ("p.png", big, "image/png")},
    )
    err = refused(r, 413, "too_large")
    assert str(cap) in err["message"]
    # The connection stays usable: the server discarded the rest of the body.
    assert client.get("/healthz").status_code == 200


@pytest.mark.usefixtures("unchanged")
def test_upload_over_the_cap_refused_while_streaming(
    client: httpx.Client, live_server: LiveServer, astronaut: Portrait
) -> None:
    """No Content-Length (chunked): the cap is counted as the body arrives."""
    cap = live_server.settings.max_upload_bytes
    boundary = "mienboundary"
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="pupils"\r\n\r\n'
        f"{astronaut.pupils_text}\r\n--{boundary}\r\nContent-Disposition: form-data; "
        f'name="photo"; filename="p.png"\r\nContent-Type: image/png\r\n\r\n'
    ).encode()
    sent = 0

    def body() -> Iterator[bytes]:
        nonlocal sent
        yield head
        chunk = b"\x00" * 65536
        while sent < cap + 2 * 65536:
            sent += len(chunk)
            yield chunk
        yield f"\r\n--{boundary}--\r\n".encode()

    r = client.post(
        "/api/avatars",
        content=body(),
        headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
    )
    assert "content-length" not in r.request.headers
    assert r.request.headers["transfer-encoding"] == "chunked"
    refused(r, 413, "too_large")


def test_delete_needs_the_owner_token(
    client: httpx.Client, astronaut_bundle: dict[str, bytes], live_server: LiveServer
) -> None:
    before = live_server.counts()
    body = client.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle)).json()
    url = f"/api/avatars/{body['id']}"
    refused(client.delete(url), 401, "owner_token_required")
    wrong = {"Authorization": "Bearer wrong"}  # not an owner token's form
    refused(client.delete(url, headers=wrong), 401, "bad_owner_token")
    unknown = {"Authorization": "Bearer " + "A" * 32}  # the form, no avatar's token
    refused(client.delete(url, headers=unknown), 403, "not_owner")
    assert client.get(url).status_code == 200
    auth = {"Authorization": f"Bearer {body['owner_token']}"}
    assert client.delete(url, headers=auth).status_code == 204
    refused(client.get(url), 404)
    # its owner is told it is gone; any other credential is refused as before the delete
    refused(client.delete(url, headers=auth), 404, "not_found")
    refused(client.delete(url), 401, "owner_token_required")
    refused(client.delete(url, headers=wrong), 401, "bad_owner_token")
    refused(client.delete(url, headers=unknown), 403, "not_owner")
    # Its rows are gone, and blobs no other avatar shares with it.
    assert live_server.counts() == before
