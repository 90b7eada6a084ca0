"""Metrics of closed-loop runs, computed from episode records only (PROTOCOL.md section 4).

A record is one finished episode, an EpisodeResult (evaluation/records.py; a plain dict with its
keys reads the same) read from a JSON line of
``<run dir>/records/<split>.jsonl`` or ``<run dir>/records/<split>.shard<k>of<n>.jsonl``.
The split of an episode is its record's ``split`` field, never a folder or file name.

SR, OSR and SPL are reported in percent like the paper, NE in metres. Confidence intervals
are percentile bootstrap intervals over episodes (one vectorised index draw per call).
"""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np

from ..vocab import END_REASONS, EVAL_SPLITS, SPLIT_NAMES
from .records import EpisodeResult

PROTOCOLS = {"dbfly": "oracle_success", "dense": "oracle_success_dense"}
SUCCESS_RADIUS = 10.0
NE_CAP = 500.0
PAIRED_METRICS = ("SR", "OSR", "SPL")
_FILE_RE = re.compile(r"^(?P<split>[^.]+)(\.shard\d+of\d+)?\.jsonl$")


# ----------------------------------------------------------------------------- per episode
def episode_spl(success, expert_path_length, path_length, success_radius=SUCCESS_RADIUS) -> float:
    """SPL_i = S_i * L_i / max(L_i, P_i), clipped at 0, with L_i = expert length - radius.

    A failure gives 0. When max(L_i, P_i) <= 0 (expert path within the success radius and
    no motion at all) the ratio is 0/0; it is defined as 0, the limit of the clipped formula
    (with L_i <= 0 any P_i > 0 already gives 0), so no division by zero ever happens."""
    L, P = float(expert_path_length), float(path_length)
    if not (math.isfinite(L) and math.isfinite(P)) or L < 0 or P < 0:
        raise ValueError(f"path lengths must be finite and >= 0, got expert={L}, path={P}")
    if not success:
        return 0.0
    denom = max(L - success_radius, P)
    if denom <= 0:
        return 0.0
    return max(0.0, (L - success_radius) / denom)


def _flag(r, key):
    if key not in r:
        raise ValueError(f"episode {r.get('id')!r}: missing field {key!r}")
    v = r[key]
    if isinstance(v, (bool, np.bool_)) or (isinstance(v, int) and v in (0, 1)):
        return bool(v)
    raise ValueError(f"episode {r.get('id')!r}: field {key!r} must be a bool, got {v!r}")


def _num(r, key, allow_none=False):
    if key not in r:
        raise ValueError(f"episode {r.get('id')!r}: missing field {key!r}")
    v = r[key]
    if v is None and allow_none:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"episode {r.get('id')!r}: field {key!r} must be a number, got {v!r}")
    return float(v)


def _key(r):
    for f in ("id", "split"):
        if not isinstance(r.get(f), str) or not r.get(f):
            raise ValueError(f"record without a valid {f!r}: {str(r)[:120]}")
    return r["split"], r["id"]


def _check_unique(records):
    seen = set()
    for r in records:
        k = _key(r)
        if k in seen:
            raise ValueError(f"duplicate episode id {k[1]!r} in split {k[0]!r} (an episode counted twice)")
        seen.add(k)


def _columns(records, protocol):
    """Per-episode arrays: success, oracle success (protocol's), SPL, final distance."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {tuple(PROTOCOLS)}")
    s = np.array([_flag(r, "success") for r in records], float)
    o = np.array([_flag(r, PROTOCOLS[protocol]) for r in records], float)
    spl = np.array([episode_spl(si, _num(r, "expert_path_length"), _num(r, "path_length"))
                    for si, r in zip(s, records)])
    fd = np.array([_num(r, "final_distance", allow_none=True) for r in records])
    return s, o, spl, fd


# ----------------------------------------------------------------------------- bootstrap
def _boot_index(n, n_boot, seed):
    if n < 1:
        raise ValueError("bootstrap needs at least one value")
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    return np.random.default_rng(seed).integers(0, n, size=(int(n_boot), n))


def _percentile(values, idx, alpha):
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    v = np.asarray(values, float)
    if np.ptp(v) == 0:  # constant: the interval is the point itself, exactly
        return float(v[0]), float(v[0])
    means = v[idx].mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def bootstrap_ci(values, n_boot=2000, alpha=0.05, seed=0) -> tuple[float, float]:
    """Percentile bootstrap interval (1 - alpha) of the mean of ``values``.

    One (n_boot, N) index draw from ``numpy.random.default_rng(seed)``; quantiles by numpy's
    default linear interpolation. A constant vector gives the degenerate (c, c)."""
    v = np.asarray(values, float).ravel()
    if not np.all(np.isfinite(v)):
        raise ValueError("bootstrap values must be finite")
    return _percentile(v, _boot_index(len(v), n_boot, seed), alpha)


# ----------------------------------------------------------------------------- one split
def split_metrics(records, protocol="dbfly", ne_cap=NE_CAP, ci=False, n_boot=2000, seed=0, alpha=0.05) -> dict:
    """SR, OSR, SPL (percent), NE (m) and the counts of a list of episode records."""
    records = list(records)
    if not records:
        raise ValueError("no episode records")
    _check_unique(records)
    s, o, spl, fd = _columns(records, protocol)
    n = len(records)
    ends = dict.fromkeys(END_REASONS, 0)
    fallbacks: dict[str, int] = {}
    sim_faults: dict[str, int] = {}  # simulator faults by kind, over every attempt (restarts included)
    sim_events: dict[str, int] = {}
    steps = parse_failures = restarts = 0
    for r in records:
        reason = r.get("end_reason")
        if reason not in ends:
            raise ValueError(f"episode {r['id']!r}: unknown end reason {reason!r}; known: {END_REASONS}")
        ends[reason] += 1
        steps += int(_num(r, "steps"))
        parse_failures += int(_num(r, "parse_failures"))
        fb = r.get("fallbacks") or {}
        if not isinstance(fb, dict):
            raise ValueError(f"episode {r['id']!r}: fallbacks must be a dict, got {fb!r}")
        for k, c in fb.items():
            fallbacks[k] = fallbacks.get(k, 0) + int(c)
        restarts += int(r.get("sim_restarts") or 0) + int(r.get("sim_preemptions") or 0)
        for name, acc in (("sim_faults", sim_faults), ("sim_events", sim_events)):
            for k, c in (r.get(name) or {}).items():
                acc[k] = acc.get(k, 0) + int(c)
    kept = fd <= ne_cap  # NaN (no distance) is never <= cap: excluded and counted
    out = {
        "N": n,
        "SR": 100.0 * s.mean(),
        "OSR": 100.0 * o.mean(),
        "NE": float(fd[kept].mean()) if kept.any() else None,
        "SPL": 100.0 * spl.mean(),
        "protocol": protocol,
        "ne_cap": float(ne_cap),
        "ne_n": int(kept.sum()),
        "ne_excluded": int(n - kept.sum()),
        "ne_nonfinite": int((~np.isfinite(fd)).sum()),
        "end_reasons": ends,
        "decisions": steps,
        "parse_failures": parse_failures,
        "parse_failure_rate": parse_failures / steps if steps else 0.0,
        "fallbacks": dict(sorted(fallbacks.items())),
        "sim_restarts": restarts,
        "sim_faults": dict(sorted(sim_faults.items())),
        "sim_events": dict(sorted(sim_events.items())),
        "mean_steps": steps / n,
        "mean_path_length": float(np.mean([_num(r, "path_length") for r in records])),
    }
    if ci:
        idx = _boot_index(n, n_boot, seed)  # one draw, shared by SR, OSR and SPL
        for name, col in (("SR", s), ("OSR", o), ("SPL", spl)):
            out[f"{name}_ci"] = [100.0 * x for x in _percentile(col, idx, alpha)]
        out.update(ci_n_boot=int(n_boot), ci_alpha=float(alpha), ci_seed=seed)
    return out


# ----------------------------------------------------------------------------- all splits
def _by_split(records):
    if isinstance(records, dict):
        records = [r for rs in records.values() for r in rs]
    groups: dict[str, list] = {}
    for r in records:
        groups.setdefault(_key(r)[0], []).append(r)
    for rs in groups.values():  # a fixed order (by id): a resumed run's sums and bootstrap equal the uninterrupted run's
        rs.sort(key=lambda r: str(r.get("id")))
    return groups


def metrics_by_split(records, protocol="dbfly", ci=True, n_boot=2000, seed=0, alpha=0.05, ne_cap=NE_CAP) -> dict:
    """{split: split_metrics} plus ``overall`` pooled over the evaluation splits present.

    ``records`` is a flat list or a {split: list} mapping such as :func:`load_records`'
    result; the grouping always follows each record's own ``split`` field. Lines skipped as
    truncated by :func:`load_records` are reported as ``truncated_lines`` (per split, by
    file name; the overall entry carries the total of the run)."""
    groups = _by_split(records)
    if "overall" in groups:
        raise ValueError("'overall' is reserved and cannot be a split name")
    trunc = getattr(records, "truncated_by_split", {})
    kw = dict(protocol=protocol, ne_cap=ne_cap, ci=ci, n_boot=n_boot, seed=seed, alpha=alpha)
    out = {}
    present = [s for s in EVAL_SPLITS if s in groups]
    for split in present + sorted(set(groups) - set(present)):
        out[split] = split_metrics(groups[split], **kw) | {"truncated_lines": int(trunc.get(split, 0))}
    if present:
        pooled = [r for s in present for r in groups[s]]
        out["overall"] = split_metrics(pooled, **kw) | {
            "splits": present, "truncated_lines": int(getattr(records, "truncated_lines", 0))}
    return out


# ----------------------------------------------------------------------------- paired
def _mcnemar_p(only_a, only_b):
    """Exact two-sided sign test on the discordant pairs: 2 * P(X <= min) with X ~ Bin(n, 1/2)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1))
    return min(1.0, 2 * tail / 2**n)


def paired_comparison(records_a, records_b, metric="SR", n_boot=2000, seed=0, alpha=0.05, protocol="dbfly") -> dict:
    """Difference a - b of SR, OSR or SPL (percentage points) over the same episodes.

    Episodes are matched by (split, id); the interval resamples episodes jointly (bootstrap
    of the per-episode differences). ``only_a``/``only_b``/``p_value`` are the discordant
    counts and the exact McNemar (sign test) p-value of the binary outcome named by
    ``discordance_on``: success for SR and SPL, the protocol's oracle success for OSR."""
    if metric not in PAIRED_METRICS:
        raise ValueError(f"unknown metric {metric!r} for a paired comparison; known: {PAIRED_METRICS}")
    sides = []
    for recs in (records_a, records_b):
        recs = [r for rs in _by_split(recs).values() for r in rs]
        if not recs:
            raise ValueError("no episode records")
        _check_unique(recs)
        sides.append({_key(r): r for r in recs})
    a, b = sides
    if a.keys() != b.keys():
        def few(ks):
            ks = sorted(ks)
            return ", ".join(f"{s}/{i}" for s, i in ks[:5]) + (f" (+{len(ks) - 5} more)" if len(ks) > 5 else "")
        raise ValueError(f"episode sets differ: only in a: [{few(a.keys() - b.keys())}]; "
                         f"only in b: [{few(b.keys() - a.keys())}]")
    keys = sorted(a)
    ca = _columns([a[k] for k in keys], protocol)
    cb = _columns([b[k] for k in keys], protocol)
    col = {"SR": 0, "OSR": 1, "SPL": 2}[metric]
    va, vb = 100.0 * ca[col], 100.0 * cb[col]
    ba, bb = (ca[1], cb[1]) if metric == "OSR" else (ca[0], cb[0])
    only_a, only_b = int(((ba == 1) & (bb == 0)).sum()), int(((ba == 0) & (bb == 1)).sum())
    d = va - vb
    return {
        "metric": metric, "N": len(keys), "a": float(va.mean()), "b": float(vb.mean()), "diff": float(d.mean()),
        "ci": list(_percentile(d, _boot_index(len(d), n_boot, seed), alpha)),
        "discordance_on": "success" if metric != "OSR" else PROTOCOLS[protocol],
        "only_a": only_a, "only_b": only_b, "both": int(((ba == 1) & (bb == 1)).sum()),
        "neither": int(((ba == 0) & (bb == 0)).sum()), "p_value": _mcnemar_p(only_a, only_b),
        "n_boot": int(n_boot), "seed": seed, "alpha": float(alpha),
    }


# ----------------------------------------------------------------------------- files
class RecordSet(dict):
    """{split: [record, ...]} as read by :func:`load_records`, with what was skipped.

    ``truncated_lines``: total of truncated last lines skipped; ``truncated``: their
    (file, line number); ``truncated_by_split``: counts by the file name's split; ``files``."""

    def __init__(self):
        super().__init__()
        self.truncated_lines = 0
        self.truncated: list[tuple[str, int]] = []
        self.truncated_by_split: dict[str, int] = {}
        self.files: list[str] = []


def load_records(run_dir) -> RecordSet:
    """Read every ``<run dir>/records/*.jsonl`` (shards merged), grouped by record split.

    The last line of a file that has no trailing newline and does not parse (a killed
    writer) is skipped and counted; any other malformed line raises ValueError naming file
    and line. A duplicate (split, id) across files raises, naming both places."""
    rec_dir = Path(run_dir) / "records"
    files = sorted(rec_dir.glob("*.jsonl"))
    if not files:
        raise FileNotFoundError(f"no records/*.jsonl under {run_dir}")
    out, where = RecordSet(), {}
    for path in files:
        out.files.append(str(path))
        m = _FILE_RE.match(path.name)
        file_split = m.group("split") if m else None
        lines = path.read_bytes().split(b"\n")  # a trailing newline leaves a final b""
        for no, raw in enumerate(lines, 1):
            if not raw.strip():
                continue
            try:
                r = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                if no == len(lines):  # last line, not newline-terminated: truncated
                    out.truncated_lines += 1
                    out.truncated.append((str(path), no))
                    if file_split:
                        out.truncated_by_split[file_split] = out.truncated_by_split.get(file_split, 0) + 1
                    continue
                raise ValueError(f"{path}:{no}: malformed record line ({e})") from None
            if not isinstance(r, dict):
                raise ValueError(f"{path}:{no}: a record must be a JSON object")
            r = EpisodeResult.from_record(r)
            try:
                k = _key(r)
            except ValueError as e:
                raise ValueError(f"{path}:{no}: {e}") from None
            if file_split in EVAL_SPLITS + ("train",) and k[0] != file_split:
                raise ValueError(f"{path}:{no}: record of split {k[0]!r} in a {file_split!r} file")
            if k in where:
                raise ValueError(f"duplicate episode id {k[1]!r} in split {k[0]!r}: {where[k]} and {path}:{no}")
            where[k] = f"{path}:{no}"
            out.setdefault(k[0], []).append(r)
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_metrics(run_dir, metrics) -> Path:
    """Write ``<run dir>/metrics.json`` as {split: {SR, OSR, NE, SPL, ...}} (atomic replace)."""
    path = Path(run_dir) / "metrics.json"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_jsonable(metrics), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------- table
def format_table(metrics_by_split, splits=EVAL_SPLITS) -> str:
    """Plain-text table: per split SR, OSR, NE, SPL (paper order, 2 decimals) with the
    bootstrap intervals as [lo, hi] when present, then end reasons and counts."""
    def val(m, k):
        v = m.get(k)
        s = "-" if v is None else f"{v:.2f}"
        if m.get(f"{k}_ci") is not None:
            lo, hi = m[f"{k}_ci"]
            s += f" [{lo:.2f}, {hi:.2f}]"
        return s

    head = ["Split", "N", "SR", "OSR", "NE", "SPL"]
    rows, ends = [], []
    for sp in splits:
        name = SPLIT_NAMES.get(sp, sp)
        m = metrics_by_split.get(sp)
        if m is None:
            rows.append([name, "0", "-", "-", "-", "-"])
            ends.append([name] + ["-"] * (len(END_REASONS) + 4))
            continue
        rows.append([name, str(m["N"])] + [val(m, k) for k in ("SR", "OSR", "NE", "SPL")])
        ends.append([name] + [str(m["end_reasons"][r]) for r in END_REASONS] + [
            f"{m['parse_failures']}/{m['decisions']}", str(sum(m["fallbacks"].values())),
            str(m["ne_excluded"]), str(m.get("truncated_lines", 0))])

    def render(header, body):
        w = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

        def fmt(r):
            return "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r))

        return [fmt(header), "  ".join("-" * x for x in w)] + [fmt(r) for r in body]

    lines = render(head, rows) + [""] + render(
        ["End reasons"] + list(END_REASONS) + ["parse_fail", "fallbacks", "ne_excl", "truncated"], ends)
    return "\n".join(lines) + "\n"
