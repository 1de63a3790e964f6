"""Previews of a sequence folder: its frames with the ground-truth skeleton, a track's, or both.

`draw_skeleton` is the drawing (the skeleton's edges, each in its side's colour from
simbench.skeleton_drawing: left and right limbs told apart; joints filled where visible, hollow
where hidden). `write_preview` writes preview/contact_sheet.png (evenly spaced frames in a grid) and
preview/preview.mp4 (every frame, at the sequence's frame rate; needs imageio-ffmpeg): the ground
truth where gt.npz exists, and with a track (`--track`) its best mode over it and its other modes
faintly, named after the track (preview/<track>_contact_sheet.png, preview/<track>.mp4), so a
user's own footage without ground truth can be looked at too. Both files are written to temporary
names and renamed, so a failed run leaves no partial file.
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
from simbench.skeleton_drawing import edge_rgb, skeleton_edges
from tracker.camera import project_cam
from tracker.errors import InputError
from tracker.sequence_input import GT_FILE, load_sequence_input
from tracker.skeleton import SKELETONS

PREVIEW_DIR, SHEET_FILE, VIDEO_FILE = "preview", "contact_sheet.png", "preview.mp4"
_VISIBLE_BGR, _HIDDEN_BGR = (0, 255, 0), (0, 0, 255)
MODE_ALPHA = 0.35   # the track's other modes, drawn faintly under its best


def draw_skeleton(rgb: np.ndarray, joints_2d: np.ndarray, visible: np.ndarray | None, joint_names,
                  edges, *, width: int = 1, alpha: float = 1.0) -> np.ndarray:
    """A copy of `rgb` (H, W, 3) with the skeleton's `edges` (joint-index pairs) and joints (J, 2
    pixels; non-finite ones skipped) drawn; joints marked visible / hidden when `visible` is given.
    alpha < 1 blends the drawing into the image."""
    img = np.ascontiguousarray(rgb[..., ::-1]).copy()
    scale = max(1, round(img.shape[0] / 240))
    ok = np.isfinite(joints_2d).all(axis=1) & (np.abs(np.nan_to_num(joints_2d)) < 1e5).all(axis=1)
    pts = [tuple(int(round(v)) for v in p) if good else None for p, good in zip(np.nan_to_num(joints_2d), ok)]
    for a, b in edges:
        if pts[a] is not None and pts[b] is not None:
            r, g, bl = edge_rgb(joint_names, a, b)
            cv2.line(img, pts[a], pts[b], (bl, g, r), width * scale, cv2.LINE_AA)
    if visible is not None:
        for p, vis in zip(pts, visible):
            if p is not None:
                cv2.circle(img, p, 2 * scale, _VISIBLE_BGR if vis else _HIDDEN_BGR, -1 if vis else scale, cv2.LINE_AA)
    out = np.ascontiguousarray(img[..., ::-1])
    if alpha < 1.0:
        out = cv2.addWeighted(out, alpha, np.ascontiguousarray(rgb), 1.0 - alpha, 0.0)
    return out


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


def _track_2d(seq, track: Path) -> tuple[np.ndarray, np.ndarray]:
    """The track's best mode (T, J, 2) and its other modes (T, K, J, 2, NaN where none), in pixels."""
    from simbench.evaluation.evaluation import load_track

    tr = load_track(track, seq.root)
    K = seq.camera.K
    best = project_cam(K, np.asarray(tr["joints_cam"], float))
    modes = np.asarray(tr["modes_joints_cam"], float)
    return best, project_cam(K, modes.reshape(-1, 3)).reshape(modes.shape[:-1] + (2,))


def write_preview(seq_dir: str | Path, *, tiles: int = 12, track: str | Path | None = None) -> tuple[Path, Path]:
    """Write the contact sheet and the MP4 of `seq_dir` (with `track` drawn when given); returns their paths."""
    imageio = _video_writer()
    if tiles < 1:
        raise InputError("--tiles", "--tiles", f"a positive integer, got {tiles}")
    seq = load_sequence_input(seq_dir)
    gt = None
    if (Path(seq_dir) / GT_FILE).exists():
        gt = load_ground_truth(seq_dir)
        if gt.joints_2d.shape[0] != seq.num_frames or gt.joint_names != seq.joint_names:
            raise InputError(Path(seq_dir) / GT_FILE, "joints_2d", "one row per frame of meta.json, joints in its order")
    elif track is None:
        raise InputError(Path(seq_dir) / GT_FILE, "file", "must exist to draw the ground truth (or pass --track X.npz)")
    best, modes = _track_2d(seq, Path(track)) if track is not None else (None, None)
    edges = skeleton_edges(SKELETONS[seq.body_model])
    out = Path(seq_dir) / PREVIEW_DIR
    out.mkdir(exist_ok=True)
    stem = Path(track).stem if track is not None else None
    sheet_path = out / (f"{stem}_{SHEET_FILE}" if stem else SHEET_FILE)
    video_path = out / (f"{stem}.mp4" if stem else VIDEO_FILE)
    picks = set(np.unique(np.linspace(0, seq.num_frames - 1, min(tiles, seq.num_frames)).round().astype(int)).tolist())
    sheet_tiles, labels = [], []
    fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{video_path.name}.", suffix=".mp4")
    os.close(fd)
    try:
        with imageio.get_writer(tmp, fps=seq.fps, codec="libx264", quality=7, macro_block_size=8) as video:
            for t in range(seq.num_frames):
                img = seq.frame(t)
                if gt is not None:
                    img = draw_skeleton(img, gt.joints_2d[t], gt.visible[t], seq.joint_names, edges,
                                        alpha=0.6 if track is not None else 1.0)
                if track is not None:
                    for mode in modes[t]:
                        img = draw_skeleton(img, mode, None, seq.joint_names, edges, alpha=MODE_ALPHA)
                    img = draw_skeleton(img, best[t], None, seq.joint_names, edges, width=2)
                video.append_data(img)
                if t in picks:
                    sheet_tiles.append(img)
                    labels.append(f"t={t} ({t / seq.fps:.2f} s)")
        os.replace(tmp, video_path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    ok, png = cv2.imencode(".png", contact_sheet(sheet_tiles, labels)[..., ::-1])
    if not ok:
        raise OSError("could not encode the contact sheet")
    write_bytes(sheet_path, png.tobytes())
    return sheet_path, video_path
