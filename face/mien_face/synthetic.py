"""Synthetic faces: procedurally drawn portraits whose landmarks are known exactly, for
demos, bots and tests (the method maps synthetic images the same way as photos). A seed
picks skin, hair and eye colours and the face's proportions; ``closed=True`` draws the
same face with its eyes shut (a user-supplied eyes-closed image, as for a photo)."""

from __future__ import annotations

import random

from PIL import Image, ImageDraw, ImageFilter

SKINS = [
    (241, 204, 178),
    (224, 172, 138),
    (198, 140, 104),
    (160, 105, 72),
    (112, 72, 50),
    (235, 190, 160),
]
HAIRS = [(40, 30, 24), (92, 60, 32), (176, 132, 72), (20, 20, 22), (130, 60, 30), (200, 190, 170)]
IRISES = [(70, 110, 160), (90, 60, 35), (60, 110, 70), (50, 40, 30), (110, 120, 130)]

Point = tuple[float, float]


def make_face(
    seed: int, size: tuple[int, int] = (480, 600), *, closed: bool = False
) -> tuple[Image.Image, tuple[float, float, float, float], Point]:
    """A portrait, its pupils (x1, y1, x2, y2) and nose tip, in pixels of ``size``."""
    rnd = random.Random(seed)
    skin = rnd.choice(SKINS)
    hair = rnd.choice(HAIRS)
    iris_c = rnd.choice(IRISES)
    w, h = size
    ss = 2  # supersampling for smooth edges
    W, H = w * ss, h * ss
    bg = (rnd.randint(150, 210), rnd.randint(160, 215), rnd.randint(170, 225))
    im = Image.new("RGB", (W, H), bg)
    d = ImageDraw.Draw(im)
    cx = W / 2 + rnd.uniform(-0.02, 0.02) * W
    ipd = W * rnd.uniform(0.2, 0.24)
    eye_y = H * rnd.uniform(0.42, 0.46)
    face_w = ipd * rnd.uniform(2.15, 2.4)
    face_top = eye_y - ipd * rnd.uniform(1.25, 1.45)
    chin = eye_y + ipd * rnd.uniform(1.75, 1.95)
    # Hair behind, head, neck.
    d.ellipse(
        (cx - face_w * 0.62, face_top - ipd * 0.35, cx + face_w * 0.62, eye_y + ipd * 0.9),
        fill=hair,
    )
    d.rectangle((cx - ipd * 0.5, eye_y + ipd * 1.2, cx + ipd * 0.5, H), fill=_shade(skin, 0.85))
    d.ellipse((cx - face_w / 2, face_top, cx + face_w / 2, chin), fill=skin)
    # Fringe.
    d.chord(
        (cx - face_w * 0.55, face_top - ipd * 0.5, cx + face_w * 0.55, face_top + ipd * 0.75),
        180,
        360,
        fill=hair,
    )
    # Cheek shading and blush.
    for sx in (-1, 1):
        bx = cx + sx * ipd * 0.62
        d.ellipse(
            (bx - ipd * 0.22, eye_y + ipd * 0.45, bx + ipd * 0.22, eye_y + ipd * 0.78),
            fill=_mix(skin, (220, 120, 120), 0.18),
        )
    # Eyes: sclera almond, iris, pupil, lids.
    pupils: list[Point] = []
    brow_lift = rnd.uniform(0.36, 0.44) * ipd
    for sx in (-1, 1):
        ex = cx + sx * ipd / 2
        pupils.append((ex / ss, eye_y / ss))
        ew, eh = ipd * 0.24, ipd * 0.085
        if closed:
            d.arc(
                (ex - ew, eye_y - eh * 1.2, ex + ew, eye_y + eh * 1.0),
                10,
                170,
                fill=_shade(skin, 0.45),
                width=max(2, int(ipd * 0.018)),
            )
        else:
            d.ellipse((ex - ew, eye_y - eh, ex + ew, eye_y + eh), fill=(245, 243, 238))
            r = ipd * 0.092
            d.ellipse((ex - r, eye_y - r, ex + r, eye_y + r), fill=iris_c)
            pr = r * 0.42
            d.ellipse((ex - pr, eye_y - pr, ex + pr, eye_y + pr), fill=(12, 10, 10))
            d.ellipse(
                (
                    ex - pr * 0.2 + r * 0.3,
                    eye_y - r * 0.45,
                    ex + pr * 0.5 + r * 0.3,
                    eye_y - r * 0.45 + pr * 0.7,
                ),
                fill=(250, 250, 250),
            )
            # Upper and lower lid skin hides the iris top and bottom.
            d.chord(
                (ex - ew * 1.3, eye_y - eh * 3.2, ex + ew * 1.3, eye_y - eh * 0.95),
                0,
                180,
                fill=skin,
            )
            d.chord(
                (ex - ew * 1.3, eye_y - eh * 3.2, ex + ew * 1.3, eye_y - eh * 0.95),
                180,
                360,
                fill=skin,
            )
            d.arc(
                (ex - ew, eye_y - eh, ex + ew, eye_y + eh),
                180,
                360,
                fill=_shade(skin, 0.35),
                width=max(2, int(ipd * 0.02)),
            )
        # Brow: a thick arc.
        by = eye_y - brow_lift
        d.arc(
            (ex - ipd * 0.3, by - ipd * 0.02, ex + ipd * 0.3, by + ipd * 0.3),
            200,
            340,
            fill=_shade(hair, 0.8),
            width=max(3, int(ipd * 0.055)),
        )
    # Nose: bridge shading, tip, nostrils.
    nose_y = eye_y + ipd * rnd.uniform(0.68, 0.78)
    d.line(
        (cx - ipd * 0.07, eye_y + ipd * 0.1, cx - ipd * 0.1, nose_y - ipd * 0.05),
        fill=_shade(skin, 0.85),
        width=max(2, int(ipd * 0.03)),
    )
    d.ellipse(
        (cx - ipd * 0.13, nose_y - ipd * 0.08, cx + ipd * 0.13, nose_y + ipd * 0.07),
        fill=_shade(skin, 0.93),
    )
    for sx in (-1, 1):
        nx = cx + sx * ipd * 0.09
        d.ellipse(
            (nx - ipd * 0.04, nose_y, nx + ipd * 0.04, nose_y + ipd * 0.045),
            fill=_shade(skin, 0.55),
        )
    # Mouth: lips and the line between them.
    my = eye_y + ipd * rnd.uniform(1.08, 1.18)
    mw = ipd * rnd.uniform(0.36, 0.44)
    lip = _mix(skin, (170, 60, 70), 0.55)
    d.chord((cx - mw, my - ipd * 0.09, cx + mw, my + ipd * 0.02), 180, 360, fill=lip)
    d.chord((cx - mw, my - ipd * 0.1, cx + mw, my + ipd * 0.12), 0, 180, fill=_shade(lip, 1.08))
    d.line(
        (cx - mw, my - ipd * 0.005, cx + mw, my - ipd * 0.005),
        fill=_shade(lip, 0.5),
        width=max(2, int(ipd * 0.018)),
    )
    im = im.filter(ImageFilter.GaussianBlur(ss * 0.6)).resize((w, h), Image.Resampling.LANCZOS)
    right, left = pupils  # image-left first (the subject's right)
    return im, (right[0], right[1], left[0], left[1]), (cx / ss, nose_y / ss)


def _shade(c: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    return (min(int(c[0] * k), 255), min(int(c[1] * k), 255), min(int(c[2] * k), 255))


def _mix(a: tuple[int, int, int], b: tuple[int, int, int], t: float) -> tuple[int, int, int]:
    return (
        int(a[0] + (b[0] - a[0]) * t),
        int(a[1] + (b[1] - a[1]) * t),
        int(a[2] + (b[2] - a[2]) * t),
    )
