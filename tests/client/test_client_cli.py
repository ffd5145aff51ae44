"""The ``mien`` client commands as a user runs them, against a real server: bots make
their avatars and the room, ``watch`` and ``record`` join it as viewers through the room
book, ``render-recording`` writes a GIF; bad input is one line on stderr and exit 2."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from client_helpers import ServerThread
from PIL import Image

from mien_cli import main
from mien_client.recording import read_recording

pytestmark = pytest.mark.gl


def test_bot_watch_record_render(
    server: ServerThread, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    codes: list[int] = []
    bots = threading.Thread(
        target=lambda: codes.append(
            main(
                [
                    "bot",
                    "--server",
                    server.url,
                    "--room",
                    "cli",
                    "--count",
                    "2",
                    "--script",
                    "meeting",
                    "--duration",
                    "4",
                ]
            )
        )
    )
    bots.start()
    try:
        deadline = time.monotonic() + 15
        while "bot 1:" not in capsys.readouterr().err and time.monotonic() < deadline:
            time.sleep(0.1)
        png, rec, gif = tmp_path / "frame.png", tmp_path / "m.rec", tmp_path / "m.gif"
        assert main(["watch", "--server", server.url, "--room", "cli", "--out", str(png)]) == 0
        img = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
        assert img.shape == (128, 256, 3)
        for cell in (img[:, :128], img[:, 128:]):  # a face in each cell
            assert (np.abs(cell - cell[0, 0]).sum(axis=2) > 30).mean() > 0.3
        args = ["record", "--server", server.url, "--room", "cli", "--out", str(rec)]
        assert main([*args, "--duration", "1.5"]) == 0
        assert "B per avatar-minute" in capsys.readouterr().err
        assert read_recording(rec).frames > 3
        assert main(["render-recording", str(rec), "--out", str(gif), "--fps", "8"]) == 0
        err = capsys.readouterr().err
        assert "100%" in err and "wrote" in err
        said = re.search(r"wrote \S+: (\d+) frames at 8 fps", err)
        assert said, err
        n = int(said.group(1))
        assert n >= 10, f"a 1.5 s recording at 8 fps gave {n} frames"
        with Image.open(gif) as g:
            # the GIF writer folds a frame identical to the one before into its
            # duration, so it is the playing time that must match, not the count
            assert g.size == (256, 128) and g.n_frames >= 2, "the GIF does not animate"
            ms = 0
            for i in range(g.n_frames):
                g.seek(i)
                ms += g.info["duration"]
        assert abs(ms - n * 125) <= 125, f"{n} frames at 8 fps play for {ms} ms"
    finally:
        bots.join(20)
    assert codes == [0]


@pytest.mark.parametrize("damage", ["truncate", "flip", "foreign"])
def test_damaged_recording_is_one_line_not_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str
) -> None:
    from mien_client.recording import RecordingWriter

    p = tmp_path / "r.rec"
    w = RecordingWriter(p, {})
    for k in range(30):
        w.message(bytes([0x80, 1, k, 0]), w.t0 + k / 10)
    w.close()
    data = bytearray(p.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        data[len(data) // 2] ^= 0xFF
    else:
        data = bytearray(b"GIF89a not a recording")
    p.write_bytes(bytes(data))
    code = main(["render-recording", str(p), "--out", str(tmp_path / "x.gif")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1
    assert err.startswith("mien render-recording: ")
    assert {"truncate": "truncated", "flip": "checksum", "foreign": "not a mien"}[damage] in err
    assert not (tmp_path / "x.gif").exists()


def test_user_errors(
    server: ServerThread, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "s.yaml"
    bad.write_text("events: [{t: 0, expression: glee}]")
    cases = [
        (
            ["bot", "--server", server.url, "--room", "x", "--script", str(bad)],
            "unknown expression",
        ),
        (
            ["bot", "--server", server.url, "--room", "x", "--random", "--photo", str(bad)],
            "--pupils",
        ),
        (["record", "--server", server.url, "--room", "nowhere", "--out", "r.rec"], "no room"),
        (
            ["watch", "--server", "http://127.0.0.1:9", "--room", "x", "--out", "f.png"],
            "cannot reach",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
