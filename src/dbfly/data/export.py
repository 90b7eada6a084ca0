"""Export a variant's SFT samples in LLaMA-Factory's multimodal ShareGPT format."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..prompting import llamafactory_user_text, system_prompt
from .samples import SampleSet
from .uav_vln_fov import load_frame_images
from .validate import require_files

FORMATS = ("llamafactory",)


def _frame_image_paths(ep, t: int, image_dir: Path, cache: dict, counts: dict) -> list[str]:
    """Stored PNGs when the episode has them; else render once into image_dir."""
    key = (ep.id, t)
    if key in cache:
        return cache[key]
    ex = ep.extras
    if "front_dir" in ex and "down_dir" in ex:
        paths = [str(Path(ex["front_dir"]) / f"{t:06d}.png"), str(Path(ex["down_dir"]) / f"{t:06d}.png")]
    else:
        from PIL import Image

        front, down = load_frame_images(ep, t)
        d = image_dir / ep.split / ep.id
        d.mkdir(parents=True, exist_ok=True)
        paths = []
        for view, im in (("front", front), ("down", down)):
            p = d / f"{t:06d}_{view}.png"
            Image.fromarray(im).save(p)
            paths.append(str(p.resolve()))
        counts["rendered"] += 2
    cache[key] = paths
    return paths


def export_llamafactory(sample_set: SampleSet, episodes: Sequence, out_dir: str | Path, dataset_name: str) -> dict:
    """Write <dataset_name>.json (messages, images) and its dataset_info.json entry.

    Raises DatasetError (nothing written) when an image the records name does not exist."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    var = sample_set.variant
    sys_prompt = system_prompt(var)
    cache: dict = {}
    counts = {"rendered": 0}
    records = []
    for s in sample_set.samples:
        ep = episodes[s.episode_index]
        records.append({
            "system": sys_prompt,
            "messages": [
                {"role": "user", "content": llamafactory_user_text(s.instruction, s.prior, s.corridor_state, var)},
                {"role": "assistant", "content": s.answer},
            ],
            "images": _frame_image_paths(ep, s.t, out / "images", cache, counts),
        })
    # A stored PNG may have gone since the load: write nothing rather than a dataset pointing at nothing.
    require_files((p for r in records for p in r["images"]), "image")
    data_file = out / f"{dataset_name}.json"
    data_file.write_text(json.dumps(records, indent=1))
    info_path = out / "dataset_info.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    info[dataset_name] = {
        "file_name": data_file.name,
        "formatting": "sharegpt",
        "columns": {"messages": "messages", "images": "images", "system": "system"},
        "tags": {"role_tag": "role", "content_tag": "content", "user_tag": "user", "assistant_tag": "assistant"},
    }
    info_path.write_text(json.dumps(info, indent=2))
    return {"dataset": dataset_name, "file": str(data_file), "samples": len(records),
            "images_rendered": counts["rendered"], "frames": len(cache)}
