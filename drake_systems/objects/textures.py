"""Procedural diffuse textures (numpy + OpenCV), seeded: printed paper, corrugated board, can labels,
plastic and film. Every function returns an RGB uint8 image (H, W, 3); row 0 is the top of the image
(texture v = 1 in OBJ convention).
"""

from __future__ import annotations

import string

import cv2
import numpy as np

from drake_systems.objects.shapes import smooth_noise

FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_COMPLEX)


def solid(size: tuple[int, int], rgb) -> np.ndarray:
    img = np.empty((size[0], size[1], 3), np.uint8)
    img[:] = np.clip(np.asarray(rgb), 0, 255).astype(np.uint8)
    return img


def add_grain(rng: np.random.Generator, img: np.ndarray, strength: float, cells: int = 12) -> np.ndarray:
    """Low-frequency shading (stains, uneven lighting on the material) + per-pixel grain."""
    h, w = img.shape[:2]
    low = smooth_noise(rng, (h, w), cells)[..., None] * strength
    high = rng.normal(0.0, strength * 0.35, size=(h, w, 1))
    return np.clip(img.astype(np.float32) * (1.0 + (low + high) / 255.0 * 2.0), 0, 255).astype(np.uint8)


def random_words(rng: np.random.Generator, n: int) -> str:
    letters = np.array(list(string.ascii_uppercase + string.ascii_lowercase))
    return " ".join("".join(rng.choice(letters, rng.integers(2, 9))) for _ in range(n))


def text_lines(rng: np.random.Generator, img: np.ndarray, box: tuple[int, int, int, int], ink, line_px: int) -> None:
    """Fill ``box`` (x0, y0, x1, y1) with rows of word-like dashes: body text seen from ~1 m."""
    x0, y0, x1, y1 = box
    y = y0
    while y + line_px <= y1:
        x = x0 + (int(rng.integers(0, 3 * line_px)) if rng.random() < 0.15 else 0)
        end = x1 - (int(rng.integers(0, (x1 - x0) // 2 + 1)) if rng.random() < 0.12 else 0)
        while x < end:
            word = int(rng.integers(line_px, 5 * line_px))
            cv2.rectangle(img, (x, y), (min(x + word, end), y + max(1, line_px // 3)), ink, -1)
            x += word + max(2, line_px // 2)
        y += line_px + max(1, line_px // 2)


def headline(rng: np.random.Generator, img: np.ndarray, origin: tuple[int, int], width: int, ink) -> None:
    scale = float(rng.uniform(0.35, 0.8)) * img.shape[1] / 256
    cv2.putText(img, random_words(rng, int(rng.integers(1, 4))), origin, FONTS[rng.integers(len(FONTS))],
                scale, ink, max(1, int(round(2 * scale))), cv2.LINE_AA)


def photo(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """A 'printed photo': smooth colourful blobs."""
    h, w = shape
    channels = [smooth_noise(rng, (h, w), int(rng.integers(2, 6))) for _ in range(3)]
    base = rng.uniform(60, 200, 3)
    return np.clip(np.stack(channels, -1) * 90 + base, 0, 255).astype(np.uint8)


def paper_texture(rng: np.random.Generator, kind: str, size: int = 256) -> np.ndarray:
    """Printed paper: ``office`` (white, body text), ``newspaper`` (grey, columns, photo),
    ``magazine`` (colour blocks and photos), ``plain`` (white/grey, barely printed)."""
    if kind == "newspaper":
        paper = rng.uniform(205, 230) * np.array([1.0, 0.99, 0.95])
    elif kind == "plain":
        paper = rng.uniform(200, 250) * np.array([1.0, 1.0, rng.uniform(0.93, 1.0)])
    else:
        paper = rng.uniform(225, 252) * np.array([1.0, 1.0, rng.uniform(0.96, 1.0)])
    img = solid((size, size), paper)
    ink = tuple(int(v) for v in rng.uniform(50, 110) * np.ones(3))
    margin = int(size * rng.uniform(0.06, 0.12))
    if kind == "office":
        headline(rng, img, (margin, margin + size // 16), size - 2 * margin, ink)
        text_lines(rng, img, (margin, margin + size // 10, size - margin, size - margin), ink, int(rng.integers(3, 6)))
    elif kind == "newspaper":
        headline(rng, img, (margin, margin + size // 12), size - 2 * margin, ink)
        columns = int(rng.integers(2, 5))
        col_w = (size - 2 * margin) // columns
        for c in range(columns):
            x0 = margin + c * col_w
            top = margin + size // 8
            if rng.random() < 0.4:
                ph = int(col_w * rng.uniform(0.6, 1.2))
                gray = cv2.cvtColor(photo(rng, (ph, col_w - 4)), cv2.COLOR_RGB2GRAY)
                img[top:top + ph, x0:x0 + col_w - 4] = np.repeat(gray[..., None], 3, -1)[: size - top]
                top += ph + 4
            text_lines(rng, img, (x0, top, x0 + col_w - 4, size - margin), ink, 3)
    elif kind == "magazine":
        for _ in range(int(rng.integers(1, 4))):
            x0, y0 = rng.integers(0, size // 2, 2)
            bw, bh = rng.integers(size // 5, size // 2, 2)
            block = photo(rng, (int(bh), int(bw))) if rng.random() < 0.6 else solid((int(bh), int(bw)),
                                                                                     rng.uniform(30, 240, 3))
            img[y0:y0 + bh, x0:x0 + bw] = block[: size - y0, : size - x0]
        headline(rng, img, (margin, size - margin), size - 2 * margin, tuple(int(v) for v in rng.uniform(0, 255, 3)))
        text_lines(rng, img, (margin, size // 2, size // 2, size - margin - size // 10), ink, 3)
    else:
        if rng.random() < 0.5:
            text_lines(rng, img, (margin, margin, size - margin, int(size * rng.uniform(0.2, 0.6))), ink, 4)
    return add_grain(rng, img, 6.0)


def cardboard_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Brown corrugated board: flute ridges, packing tape, sometimes a printed logo/text."""
    brown = np.array([rng.uniform(150, 200), rng.uniform(105, 140), rng.uniform(60, 90)])
    img = solid((size, size), brown).astype(np.float32)
    period = rng.uniform(3.0, 6.0)
    flutes = 0.06 * np.sin(np.arange(size) * 2 * np.pi / period)
    img *= (1.0 + flutes)[None, :, None] if rng.random() < 0.5 else (1.0 + flutes)[:, None, None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.6:  # packing tape
        y = int(rng.integers(size // 4, 3 * size // 4))
        half = int(rng.integers(size // 20, size // 10))
        tape = np.array([rng.uniform(190, 230), rng.uniform(160, 200), rng.uniform(110, 150)])
        if rng.random() < 0.3:
            tape = rng.uniform(200, 245) * np.ones(3)
        img[y - half:y + half] = (0.4 * img[y - half:y + half] + 0.6 * tape).astype(np.uint8)
    if rng.random() < 0.6:  # printed marks
        ink = tuple(int(v) for v in (rng.uniform(10, 60, 3) if rng.random() < 0.7 else rng.uniform(0, 200, 3)))
        headline(rng, img, (int(size * 0.1), int(size * rng.uniform(0.2, 0.9))), size, ink)
        if rng.random() < 0.5:
            c = tuple(int(v) for v in rng.integers(size // 4, 3 * size // 4, 2))
            cv2.circle(img, c, int(rng.integers(size // 14, size // 6)), ink, int(rng.integers(2, 5)), cv2.LINE_AA)
    return add_grain(rng, img, 10.0, cells=8)


def can_texture(rng: np.random.Generator, cap_fraction: float, size: int = 256) -> np.ndarray:
    """Drink/food can unrolled (u around, v along the profile): metal ends and a printed label band."""
    metal = rng.uniform(150, 215) * np.array([1.0, 1.0, rng.uniform(1.0, 1.06)])
    img = solid((size, size), metal)
    band0, band1 = int(size * cap_fraction), int(size * (1 - cap_fraction))
    label = rng.uniform(20, 235, 3)
    if rng.random() < 0.15:
        label = metal  # bare metal can
    img[band0:band1] = label.astype(np.uint8)
    for _ in range(int(rng.integers(1, 4))):
        y = int(rng.integers(band0, max(band0 + 1, band1 - 10)))
        cv2.rectangle(img, (0, y), (size, y + int(rng.integers(4, 24))),
                      tuple(int(v) for v in rng.uniform(0, 255, 3)), -1)
    if rng.random() < 0.8:
        cx = int(rng.integers(size // 6, size // 2))
        cv2.circle(img, (cx, (band0 + band1) // 2), int(rng.integers(size // 14, size // 7)),
                   tuple(int(v) for v in rng.uniform(0, 255, 3)), -1, cv2.LINE_AA)
        headline(rng, img, (cx + size // 8, (band0 + band1) // 2), size // 2, (255, 255, 255))
    # vertical brushed-metal streaks read as specular highlights from above
    streak = 1.0 + 0.12 * np.cos(np.linspace(0, 4 * np.pi, size))[None, :, None]
    img = np.clip(img.astype(np.float32) * streak, 0, 255).astype(np.uint8)
    return add_grain(rng, img, 4.0)


def plastic_texture(rng: np.random.Generator, clear: bool, cap_fraction: float, size: int = 256) -> np.ndarray:
    """Bottle/cup/tray plastic: clear PET (pale blue-grey with highlights) or a coloured opaque body,
    optional label band and a coloured cap at the top rows."""
    if clear:
        body = np.array([rng.uniform(185, 225), rng.uniform(205, 235), rng.uniform(215, 245)])
    else:
        palette = np.array([[230, 230, 225], [40, 90, 200], [220, 50, 40], [40, 160, 70], [240, 200, 40],
                            [30, 30, 35], [240, 130, 30]], float)
        body = palette[rng.integers(len(palette))] * rng.uniform(0.85, 1.05)
    img = solid((size, size), body).astype(np.float32)
    highlights = 1.0 + (0.25 if clear else 0.1) * np.maximum(0, np.cos(np.linspace(0, 6 * np.pi, size))) ** 8
    img *= highlights[None, :, None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.6:  # label
        y0 = int(size * rng.uniform(0.35, 0.5))
        y1 = y0 + int(size * rng.uniform(0.12, 0.25))
        img[y0:y1] = rng.uniform(20, 240, 3).astype(np.uint8)
        ink = tuple(int(v) for v in rng.uniform(0, 255, 3))
        headline(rng, img, (int(rng.integers(0, size // 2)), y1 - 4), size, ink)
    cap = int(size * cap_fraction)
    if cap > 0:
        img[:cap] = rng.uniform(20, 240, 3).astype(np.uint8)
    return add_grain(rng, img, 4.0)


def film_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Soft plastic bag/film: bright or translucent-looking colour, wrinkle streaks, sometimes a print."""
    palette = np.array([[235, 235, 240], [30, 30, 35], [40, 110, 220], [220, 40, 40], [250, 210, 40],
                        [60, 180, 80], [240, 120, 180], [200, 220, 235], [250, 140, 20]], float)
    base = palette[rng.integers(len(palette))] * rng.uniform(0.85, 1.05)
    img = solid((size, size), base).astype(np.float32)
    wrinkles = smooth_noise(rng, (size, size), int(rng.integers(10, 24)))
    angle = rng.uniform(0, np.pi)
    yy, xx = np.mgrid[0:size, 0:size]
    streaks = np.sin((xx * np.cos(angle) + yy * np.sin(angle)) * rng.uniform(0.15, 0.4) + 6 * wrinkles)
    img *= (1.0 + 0.18 * streaks + 0.12 * wrinkles)[..., None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        headline(rng, img, (int(size * 0.15), int(size * rng.uniform(0.3, 0.8))), size,
                 tuple(int(v) for v in rng.uniform(0, 255, 3)))
    return add_grain(rng, img, 5.0)
