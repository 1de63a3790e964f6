"""Previews of a sequence folder: its frames with the ground-truth skeleton drawn on them.

`draw_skeleton` is the drawing (limbs from meta.json, joints filled where gt.npz says visible,
hollow where hidden). `write_preview` writes preview/contact_sheet.png (evenly spaced frames in a
grid) and preview/preview.mp4 (every frame, at the sequence's frame rate; needs imageio-ffmpeg).
Both files are written to temporary names and renamed, so a failed run leaves no partial file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from simbench.atomic import write_bytes
from simbench.sequence import load_ground_truth
from tracker.errors import InputError
from tracker.sequence_input import load_sequence_input

PREVIEW_DIR, SHEET_FILE, VIDEO_FILE = "preview", "contact_sheet.png", "preview.mp4"
_LIMB_BGR, _VISIBLE_BGR, _HIDDEN_BGR = (0, 255, 255), (0, 255, 0), (0, 0, 255)


def draw_skeleton(rgb: np.ndarray, joints_2d: np.ndarray, visible: np.ndarray, joint_names, limbs) -> np.ndarray:
    """A copy of `rgb` (H, W, 3) with limbs (pairs of joint names) and joints (J, 2 pixels) drawn."""
    img = np.ascontiguousarray(rgb[..., ::-1]).copy()
    index = {n: i for i, n in enumerate(joint_names)}
    scale = max(1, round(img.shape[0] / 240))
    pts = [tuple(int(round(v)) for v in p) for p in joints_2d]
    for a, b in limbs:
        cv2.line(img, pts[index[a]], pts[index[b]], _LIMB_BGR, scale, cv2.LINE_AA)
    for p, vis in zip(pts, visible):
        cv2.circle(img, p, 2 * scale, _VISIBLE_BGR if vis else _HIDDEN_BGR, -1 if vis else scale, cv2.LINE_AA)
    return np.ascontiguousarray(img[..., ::-1])


def contact_sheet(tiles: list[np.ndarray], labels: list[str], cols: int = 4, tile_width: int = 320) -> np.ndarray:
    """Tiles (H, W, 3) RGB scaled to `tile_width` and laid out in rows of `cols`, each labelled."""
    h, w = tiles[0].shape[:2]
    th = int(round(h * tile_width / w))
    rows = -(-len(tiles) // cols)
    sheet = np.zeros((rows * th, cols * tile_width, 3), np.uint8)
    for k, (tile, label) in enumerate(zip(tiles, labels)):
        small = cv2.resize(tile, (tile_width, th), interpolation=cv2.INTER_AREA)
        cv2.putText(small, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        r, c = divmod(k, cols)
        sheet[r * th:(r + 1) * th, c * tile_width:(c + 1) * tile_width] = small
    return sheet


def _video_writer():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the plugin's binary; its absence is the usual failure)
    except ImportError:
        raise InputError("imageio-ffmpeg", "package", "installed to write preview.mp4 (pip install imageio-ffmpeg)") from None
    return imageio


def write_preview(seq_dir: str | Path, *, tiles: int = 12) -> tuple[Path, Path]:
    """Write the contact sheet and the MP4 of `seq_dir`; returns their paths."""
    imageio = _video_writer()
    if tiles < 1:
        raise InputError("--tiles", "--tiles", f"a positive integer, got {tiles}")
    seq = load_sequence_input(seq_dir)
    gt = load_ground_truth(seq_dir)
    if gt.joints_2d.shape[0] != seq.num_frames or gt.joint_names != seq.joint_names:
        raise InputError(Path(seq_dir) / "gt.npz", "joints_2d", "one row per frame of meta.json, joints in its order")
    out = Path(seq_dir) / PREVIEW_DIR
    out.mkdir(exist_ok=True)
    picks = set(np.unique(np.linspace(0, seq.num_frames - 1, min(tiles, seq.num_frames)).round().astype(int)).tolist())
    sheet_tiles, labels = [], []
    fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{VIDEO_FILE}.", suffix=".mp4")
    os.close(fd)
    try:
        with imageio.get_writer(tmp, fps=seq.fps, codec="libx264", quality=7, macro_block_size=8) as video:
            for t in range(seq.num_frames):
                img = draw_skeleton(seq.frame(t), gt.joints_2d[t], gt.visible[t], seq.joint_names, seq.limbs)
                video.append_data(img)
                if t in picks:
                    sheet_tiles.append(img)
                    labels.append(f"t={t} ({t / seq.fps:.2f} s)")
        os.replace(tmp, out / VIDEO_FILE)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    ok, png = cv2.imencode(".png", contact_sheet(sheet_tiles, labels)[..., ::-1])
    if not ok:
        raise OSError("could not encode the contact sheet")
    write_bytes(out / SHEET_FILE, png.tobytes())
    return out / SHEET_FILE, out / VIDEO_FILE
