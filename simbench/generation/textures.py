"""Texture images for the rendered world: real photographs, procedural clutter, clothing patterns.

Photographs come from scikit-image's bundled data (no download). Procedural textures and clothing
colours are drawn from a Generator passed in, so a seed fixes every pixel. All images are
(H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import skimage.data

# Scene photo name -> scikit-image loader name.
_PHOTO_LOADERS = {"motorcycle": "stereo_motorcycle"}
# Clothing garments and the bodies that wear them (by body name, then by segment group).
GARMENT_OF_GROUP = {
    "pelvis": "trousers", "thigh": "trousers", "shank": "trousers", "foot": "shoes",
    "thorax": "shirt", "clavicle": "shirt", "upper_arm": "shirt", "forearm": "shirt",
    "hand": "skin", "head": "head",
}
_SKIN_TONES = np.array([[224, 172, 138], [198, 134, 99], [141, 85, 54], [241, 194, 160], [110, 70, 45]], float)


@functools.lru_cache(maxsize=None)
def photo(name: str) -> np.ndarray:
    """The scikit-image photograph `name` as (H, W, 3) uint8 RGB (grey photos replicated to RGB)."""
    img = getattr(skimage.data, _PHOTO_LOADERS.get(name, name))()
    if isinstance(img, tuple):  # stereo pairs
        img = img[0]
    img = np.asarray(img)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    out = np.ascontiguousarray(img[..., :3].astype(np.uint8))
    out.setflags(write=False)
    return out


def tinted_photo(name: str, rng: np.random.Generator) -> np.ndarray:
    """`photo(name)`, colour-tinted when grey so grey photos do not all look alike."""
    img = photo(name)
    if np.all(img[..., 0] == img[..., 1]):
        tint = rng.uniform(0.55, 1.0, 3)
        return np.clip(img * tint, 0, 255).astype(np.uint8)
    return img.copy()


def random_crop(img: np.ndarray, rng: np.random.Generator, frac: float = 0.5) -> np.ndarray:
    """A random sub-window covering about `frac` of each side of `img`."""
    h, w = img.shape[:2]
    ch, cw = max(8, int(h * frac)), max(8, int(w * frac))
    y, x = rng.integers(0, h - ch + 1), rng.integers(0, w - cw + 1)
    return np.ascontiguousarray(img[y:y + ch, x:x + cw])


def _colour(rng: np.random.Generator, lo: float = 30, hi: float = 230) -> tuple[int, int, int]:
    return tuple(int(c) for c in rng.uniform(lo, hi, 3))


def procedural(rng: np.random.Generator, size: int = 512, shapes: int = 60) -> np.ndarray:
    """Edge-rich clutter: overlapping filled rectangles, discs and thick lines in random colours."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = _colour(rng)
    for _ in range(shapes):
        kind = rng.integers(3)
        c = _colour(rng, 0, 255)
        x0, y0 = (int(v) for v in rng.integers(0, size, 2))
        if kind == 0:
            x1, y1 = (int(v) for v in rng.integers(0, size, 2))
            cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
        elif kind == 1:
            cv2.circle(img, (x0, y0), int(rng.integers(5, size // 8)), c, -1)
        else:
            x1, y1 = (int(v) for v in rng.integers(0, size, 2))
            cv2.line(img, (x0, y0), (x1, y1), c, int(rng.integers(2, 12)))
    return img


def collage(rng: np.random.Generator, names: tuple[str, ...], size: tuple[int, int] = (1024, 768)) -> np.ndarray:
    """A wall of photographs: a 3x2 grid of random crops of `names`, with dark frames between them."""
    w, h = size
    img = np.full((h, w, 3), 40, np.uint8)
    cols, rows, gap = 3, 2, 10
    cw, ch = (w - gap * (cols + 1)) // cols, (h - gap * (rows + 1)) // rows
    for r in range(rows):
        for c in range(cols):
            tile = random_crop(tinted_photo(str(rng.choice(names)), rng), rng, frac=rng.uniform(0.5, 0.9))
            x, y = gap + c * (cw + gap), gap + r * (ch + gap)
            img[y:y + ch, x:x + cw] = cv2.resize(tile, (cw, ch), interpolation=cv2.INTER_AREA)
    return img


def checker(rng: np.random.Generator, size: int = 256, tiles: int = 2) -> np.ndarray:
    """A two-colour checkerboard of `tiles` x `tiles` squares (repeats seamlessly)."""
    a, b = np.array(_colour(rng, 40, 120)), np.array(_colour(rng, 140, 230))
    idx = (np.arange(size) * tiles // size)
    board = (idx[:, None] + idx[None, :]) % 2
    return np.where(board[..., None] == 0, a, b).astype(np.uint8)


def clothing(kind: str, rng: np.random.Generator, size: int = 256) -> dict[str, np.ndarray]:
    """Texture images per garment (shirt, trousers, shoes, skin, head) for clothing style `kind`.

    Textures are laid on the flesh ellipsoids with u around the body axis and v along it, so
    'stripes' are rings around each limb and 'loose-plaid' is a crossing plaid whose lines are
    displaced by smooth folds, as loose cloth is. Every pattern has hard colour edges.
    """
    skin = _SKIN_TONES[rng.integers(len(_SKIN_TONES))]
    shirt, shirt2 = np.array(_colour(rng, 40, 230)), np.array(_colour(rng, 20, 240))
    trousers, trousers2 = np.array(_colour(rng, 20, 120)), np.array(_colour(rng, 60, 200))
    shoes = np.array(_colour(rng, 10, 60))

    def flat(c):
        return np.broadcast_to(c.astype(np.uint8), (size, size, 3)).copy()

    if kind == "plain":
        shirt_img, trousers_img = flat(shirt), flat(trousers)
    elif kind == "stripes":
        period = int(rng.integers(size // 12, size // 6))
        band = ((np.arange(size) % period) < period // 2)[:, None, None]
        shirt_img = np.where(band, shirt, shirt2).astype(np.uint8).repeat(size, axis=1)
        trousers_img = flat(trousers)
    elif kind == "loose-plaid":
        yy, xx = np.mgrid[0:size, 0:size].astype(float)
        phase = rng.uniform(0, 2 * np.pi, 4)
        # Folds: smooth displacements of the pattern coordinates, a few cycles per texture.
        u = xx + 9 * np.sin(2 * np.pi * yy / size * 3 + phase[0]) + 5 * np.sin(2 * np.pi * xx / size * 5 + phase[1])
        v = yy + 9 * np.sin(2 * np.pi * xx / size * 4 + phase[2]) + 5 * np.sin(2 * np.pi * yy / size * 2 + phase[3])
        period = int(rng.integers(size // 8, size // 4))
        bu, bv = (u % period) < period * 0.3, (v % period) < period * 0.3
        thin = ((u % period) > period * 0.6) & ((u % period) < period * 0.66)
        accent = np.array(_colour(rng, 150, 255))
        img = np.where((bu & bv)[..., None], shirt2 * 0.6, np.where((bu | bv)[..., None], shirt2, shirt))
        img = np.where(thin[..., None], accent, img)
        crease = np.abs(np.sin(2 * np.pi * (u + v) / size * 3 + phase[0])) > 0.97
        shirt_img = np.clip(np.where(crease[..., None], img * 0.55, img), 0, 255).astype(np.uint8)
        tb = ((u % period) < period * 0.15)
        trousers_img = np.where(tb[..., None], trousers2, trousers).astype(np.uint8)
    else:
        raise ValueError(f"unknown clothing texture {kind!r}")
    head_img = flat(skin)
    # Hair on the top of the head (image row 0 is v = 1, the ellipsoid's +z pole) so the head's tilt is visible.
    head_img[: size // 4] = _colour(rng, 10, 90)
    return {"shirt": shirt_img, "trousers": trousers_img, "shoes": flat(shoes), "skin": flat(skin), "head": head_img}
