"""Contact sheet of an episode: front and down views along its expert path, with labels."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ..data.uav_vln_fov import load_frame_images
from ..deliberation import label_episode

_PAD, _CAPTION = 4, 26


def _frames(n_frames: int, k: int) -> list[int]:
    return sorted(set(np.linspace(0, n_frames - 1, min(k, n_frames)).round().astype(int).tolist()))


def contact_sheet(episode, path: str | Path, frames: int = 8, preset: str = "paper") -> Path:
    """Rows: front view, down view; columns: frames evenly spaced along the expert path.

    Each column is captioned with the frame index and its maneuver / stop label."""
    labels = label_episode(episode, preset)
    ts = _frames(episode.num_frames, frames)
    views = [load_frame_images(episode, t) for t in ts]
    h, w = views[0][0].shape[:2]
    header = 2 * _CAPTION
    sheet = Image.new("RGB", (len(ts) * (w + _PAD) + _PAD, header + 2 * (h + _PAD) + _CAPTION + _PAD), (250, 250, 250))
    draw = ImageDraw.Draw(sheet)
    draw.text((_PAD, 4), f"{episode.id} [{episode.split}/{episode.scene}]  prior={episode.prior}", fill=(0, 0, 0))
    draw.text((_PAD, 4 + _CAPTION // 2 + 2), episode.raw_instruction[:140], fill=(40, 40, 40))
    for j, (t, (front, down)) in enumerate(zip(ts, views)):
        x = _PAD + j * (w + _PAD)
        sheet.paste(Image.fromarray(front), (x, header))
        sheet.paste(Image.fromarray(down), (x, header + h + _PAD))
        if t < len(labels):
            r = labels[t]
            cap = f"t={t} {r['action'] or r['excluded']}" + (" STOP" if r["stop"] else "")
        else:
            cap = f"t={t} (end)"
        draw.text((x, header + 2 * (h + _PAD)), cap[:24], fill=(0, 0, 120))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
