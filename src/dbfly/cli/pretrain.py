"""`dbfly-train pretrain`: build (once) or reuse the tiny model's pretrained base and print
its held-out grounding accuracy.

    dbfly-train pretrain                                  # the default base (model=tiny)
    dbfly-train pretrain model.pretrain.vocabulary=closed  # without the unseen categories / style
"""
from __future__ import annotations

import json
import shutil
import time

from omegaconf import DictConfig

from .common import log, run_dir


def accuracy_table(report: dict) -> str:
    """Markdown: accuracy per question kind and per fact, before and after pretraining."""
    before, after = report["heldout_before"], report["heldout"]
    rows = ["| question | n | random init | pretrained | most common answer |", "|---|---|---|---|---|"]
    for kind, r in after["by_kind"].items():
        rows.append(f"| {kind} | {r['n']} | {before['by_kind'][kind]['accuracy']:.1%} | {r['accuracy']:.1%} | "
                    f"{r['majority_answer_accuracy']:.1%} |")
    rows.append(f"| all (exact match) | {after['questions']} | {before['exact_match']:.1%} | {after['exact_match']:.1%} | |")
    rows += ["", "| fact (any question stating it) | n | random init | pretrained |", "|---|---|---|---|"]
    for fact, r in after["by_fact"].items():
        rows.append(f"| {fact} | {r['n']} | {before['by_fact'][fact]['accuracy']:.1%} | {r['accuracy']:.1%} |")
    return "\n".join(rows)


def cmd_pretrain(cfg: DictConfig) -> dict:
    from ..model.factory import model_path
    from ..model.pretrain import REPORT_FILE

    if cfg.model.name != "tiny" or not cfg.model.get("pretrain", {}).get("enabled", False):
        raise SystemExit("dbfly-train pretrain: only the tiny model has a pretraining stage (model=tiny, "
                         "model.pretrain.enabled=true); a real checkpoint arrives pretrained")
    if cfg.get("threads"):
        import torch

        torch.set_num_threads(int(cfg.threads))
    started = time.time()
    path = model_path(cfg)
    report = json.loads((path / REPORT_FILE).read_text())
    out = run_dir()
    shutil.copy(path / REPORT_FILE, out / REPORT_FILE)
    built = "built" if (path / REPORT_FILE).stat().st_mtime >= started else "reused"  # written by this call or before
    log.info("pretrained base %s: %s (build took %.0f s: data %.0f, training %.0f, evaluation %.0f)", built, path,
             report["seconds"]["total"], report["seconds"]["data"], report["seconds"]["train"], report["seconds"]["eval"])
    print(f"pretrained base ({built}): {path}")
    print(f"data: {report['data']}; held out: {report['heldout_data']}")
    print(accuracy_table(report))
    return {"path": str(path), "built": built == "built", "report": report}
