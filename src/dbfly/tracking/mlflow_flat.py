"""Pure helpers of the MLflow logging: git revision without a subprocess, flattening of configs
and metrics into MLflow params/metrics, label statistics as table rows."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

_METRIC_RENAME = {"end_reasons": "end_reason", "fallbacks": "fallback"}
_BAD_KEY = re.compile(r"[^\w./\- ]")

def _tags(tags: dict) -> dict[str, str]:
    from mlflow.utils.validation import MAX_TAG_VAL_LENGTH

    return {str(k): str(v)[:MAX_TAG_VAL_LENGTH] for k, v in tags.items() if v is not None}


# ------------------------------------------------------------------------- git
def git_revision(repo_dir) -> str | None:
    """Commit id of HEAD of the git checkout containing ``repo_dir`` (read from ``.git``, no
    git process; worktrees and packed refs handled), or None outside a checkout."""
    try:
        d = Path(repo_dir).resolve()
        for root in (d, *d.parents):
            dot = root / ".git"
            if dot.is_file():  # worktree or submodule: "gitdir: <path>"
                text = dot.read_text().strip()
                if not text.startswith("gitdir:"):
                    return None
                gitdir = (root / text[len("gitdir:"):].strip()).resolve()
            elif dot.is_dir():
                gitdir = dot
            else:
                continue
            return _resolve_head(gitdir)
    except OSError:
        return None
    return None


def _resolve_head(gitdir: Path) -> str | None:
    common = gitdir
    if (gitdir / "commondir").is_file():
        common = (gitdir / (gitdir / "commondir").read_text().strip()).resolve()
    head = (gitdir / "HEAD").read_text().strip()
    for _ in range(5):  # symbolic refs may chain
        if not head.startswith("ref:"):
            return head if re.fullmatch(r"[0-9a-f]{40}([0-9a-f]{24})?", head) else None
        ref = head[4:].strip()
        for base in (gitdir, common):
            if (base / ref).is_file():
                head = (base / ref).read_text().strip()
                break
        else:
            packed = common / "packed-refs"
            lines = packed.read_text().splitlines() if packed.is_file() else []
            found = [ln.split()[0] for ln in lines if ln.endswith(" " + ref) and not ln.startswith("#")]
            return found[0] if found else None  # unborn branch: None
    return None


# ------------------------------------------------------------------------- flattening
def _param_str(v) -> str:
    return json.dumps(v, default=str) if isinstance(v, (list, tuple, dict)) else str(v)


def flatten_params(d: dict, prefix: str = "") -> dict[str, str]:
    """Nested config -> {"a.b.c": str}; lists and empty dicts become JSON strings."""
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten_params(v, key + "."))
        else:
            out[key] = _param_str(v)
    return out


def _metric_leaf(out: dict, key: str, v) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _metric_leaf(out, f"{key}/{_METRIC_RENAME.get(k, k)}", x)
    elif isinstance(v, (list, tuple)):
        if key.endswith("_ci") and len(v) == 2 and all(isinstance(x, (int, float)) for x in v):
            _metric_leaf(out, key + "_lo", v[0])
            _metric_leaf(out, key + "_hi", v[1])
    elif isinstance(v, (int, float)) and math.isfinite(v):
        out[_BAD_KEY.sub("_", key)] = float(v)


def flatten_metrics(metrics: dict) -> dict[str, float]:
    """metrics.json -> {"test/SR": ..., "test/SR_ci_lo": ..., "test/end_reason/collision": ...}.

    Numbers only (bools as 0/1): strings, None/NaN and other lists are left out."""
    out: dict[str, float] = {}
    for split, m in metrics.items():
        if isinstance(m, dict):
            _metric_leaf(out, str(split), m)
    return out


def label_stats_rows(stats: dict) -> list[dict]:
    """label_stats.json -> long rows {split, field, label, value} (numeric leaves; ``_`` keys skipped)."""
    rows = []

    def walk(split, path, v):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(split, path + (str(k),), x)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            rows.append({"split": split, "field": "/".join(path[:-1]), "label": path[-1], "value": v})

    for split, s in stats.items():
        if not str(split).startswith("_"):
            walk(str(split), (), s)
    return rows


# ------------------------------------------------------------------------- logging
