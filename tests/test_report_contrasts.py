"""dbfly-report's contrasts: each row's SR against full's, paired by seed, pooled over the seeds both
ran; expected values counted by hand from constructed episode records."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dbfly.report.contrasts import contrast_cell, contrasts_markdown, signed, study_contrasts

# successes per (key, seed, split) over the 4 episodes e0..e3 of each split
WINS = {
    ("full", 0, "test"): [1, 1, 1, 0], ("full", 0, "unobject"): [1, 0, 0, 0],
    ("full", 1, "test"): [1, 1, 0, 0], ("full", 1, "unobject"): [1, 1, 0, 0],
    ("wo_smdc", 0, "test"): [1, 0, 0, 0], ("wo_smdc", 0, "unobject"): [1, 0, 0, 1],
    ("wo_smdc", 1, "test"): [0, 0, 0, 0], ("wo_smdc", 1, "unobject"): [1, 1, 0, 0],
    ("wo_smdc", 2, "test"): [1, 1, 1, 1], ("wo_smdc", 2, "unobject"): [1, 1, 1, 1],  # full has no seed 2
    ("wo_corr", 5, "test"): [1, 1, 1, 1], ("wo_corr", 5, "unobject"): [1, 1, 1, 1],  # no seed in common
}


def _record(split, i, won):
    return {"id": f"{split}-{i:05d}", "split": split, "success": bool(won), "oracle_success": bool(won),
            "expert_path_length": 50.0, "path_length": 60.0, "final_distance": 3.0 if won else 40.0,
            "end_reason": "stop", "positions": [[0, 0, -20], [5, 0, -20]], "target": [8, 0, -22],
            "decisions": [{"action": "forward"}]}


@pytest.fixture()
def sweep(tmp_path):
    jobs = []
    for n, ((key, seed), splits) in enumerate(sorted({(k, s): None for k, s, _ in WINS}.items())):
        d = tmp_path / "sweep" / f"{n}_{key}_seed{seed}"
        (d / "records").mkdir(parents=True)
        metrics = {}
        for split in ("test", "unobject"):
            wins = WINS[(key, seed, split)]
            (d / "records" / f"{split}.jsonl").write_text("".join(json.dumps(_record(split, i, w)) + "\n"
                                                                  for i, w in enumerate(wins)))
            metrics[split] = {"SR": 100.0 * sum(wins) / 4, "OSR": 0.0, "NE": 1.0, "SPL": 0.0, "N": 4}
        (d / "config.json").write_text(json.dumps({"job_name": key, "seed": seed, "recipe_name": "grounded_dagger"}))
        (d / "metrics.json").write_text(json.dumps(metrics))
        jobs.append({"key": key, "seed": seed, "dir": str(d)})
    return tmp_path, jobs


def test_rows_against_full_paired_by_seed(sweep):
    _, jobs = sweep
    items = {it["key"]: it for it in study_contrasts("table3_ablation", jobs, n_boot=200)}
    assert set(items) == {"wo_smdc", "wo_corr"}  # full is the reference, the other rows did not run
    w = items["wo_smdc"]
    assert w["seeds"] == [0, 1] and w["unpaired"] == [2]  # seed 2: wo_smdc only, left out
    t = w["splits"]["test"]["SR"]
    # Test over seeds 0, 1 (8 pairs): wo_smdc solves 1 + 0, full 3 + 2 -> (1 - 5) / 8 = -50 pp;
    # discordant: only wo_smdc 0, only full 4 -> McNemar p = 2 * (1/2)^4 = 0.125
    assert t["diff"] == pytest.approx(-50.0) and (t["only_a"], t["only_b"]) == (0, 4)
    assert t["p_value"] == pytest.approx(0.125) and t["ci"][0] <= -50.0 <= t["ci"][1]
    u = w["splits"]["unobject"]["SR"]  # 2 + 2 against 1 + 2 -> +12.5 pp; only wo_smdc 1, only full 0 -> p 1
    assert u["diff"] == pytest.approx(12.5) and (u["only_a"], u["only_b"], u["p_value"]) == (1, 0, 1.0)
    o = w["splits"]["overall"]["SR"]  # 16 pairs: (5 - 8) / 16
    assert o["N"] == 16 and o["diff"] == pytest.approx(-18.75) and (o["only_a"], o["only_b"]) == (1, 4)
    assert items["wo_corr"]["seeds"] == [] and items["wo_corr"]["splits"] == {}
    assert study_contrasts("table3_ablation", [j for j in jobs if j["key"] != "full"]) == []  # no reference
    md = contrasts_markdown("table3_ablation", list(items.values()))
    row = next(ln for ln in md.splitlines() if ln.startswith("| w/o SMDC"))
    assert row.split(" | ")[1] == "0, 1" and row.split(" | ")[2].startswith("-50 [")
    assert "| w/o Corr | none | – | – | – | – |" in md and "w/o SMDC (2); w/o Corr (0, 1, 5)" in md


def test_a_row_whose_records_cannot_be_paired_is_shown_with_why(sweep):
    _, jobs = sweep
    bad = next(j for j in jobs if (j["key"], j["seed"]) == ("wo_smdc", 1))
    path = Path(bad["dir"]) / "records" / "test.jsonl"
    path.write_text(path.read_text().replace('"success": false, ', "", 1))  # one record loses its outcome
    items = {it["key"]: it for it in study_contrasts("table3_ablation", jobs, n_boot=50)}
    assert "field 'success'" in items["wo_smdc"]["error"] and items["wo_smdc"]["splits"] == {}
    assert "error" not in items["wo_corr"]
    md = contrasts_markdown("table3_ablation", list(items.values()))
    assert "Not compared (1 rows)" in md and "w/o SMDC: ValueError" in md and "| w/o SMDC | 0, 1 | – |" in md


def test_cell_text():
    assert signed(9.333) == "+9.3" and signed(-4.0) == "-4" and signed(0.01) == "0" and signed(12.0) == "+12"
    assert contrast_cell({"diff": -9.33, "ci": [-14.7, -4.0], "p_value": 0.0013}) == "-9.3 [-14.7, -4] p 0.001"
    assert contrast_cell({"diff": 8.0, "ci": [4.4, 11.8], "p_value": 3e-5}) == "+8 [+4.4, +11.8] p 3e-05"
    assert contrast_cell(None) == "–"


def test_dbfly_report_writes_the_contrasts(sweep):
    root, _ = sweep
    env = dict(os.environ, DBFLY_ROOT=str(root), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.report", f"report.sweep_dir={root / 'sweep'}",
                        f"report.out_dir={root / 'out'}", "report.studies=[table3_ablation]", "report.n_boot=100",
                        f"hydra.run.dir={root / 'run'}", "tracking=none"], capture_output=True, text=True, cwd=root, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    out = root / "out" / "table3_ablation"
    saved = json.loads((out / "contrasts.json").read_text())
    assert saved["reference"] == "full" and [x["key"] for x in saved["rows"]] == ["wo_smdc", "wo_corr"]
    assert saved["rows"][0]["splits"]["overall"]["SR"]["diff"] == pytest.approx(-18.75)
    assert "| w/o SMDC | 0, 1 | -50 [" in (out / "contrasts.md").read_text()
    assert '<pre class="contrasts">' in (out / "index.html").read_text()
    assert "Recipe of every row: grounded_dagger." in (out / "table3_ablation.md").read_text()
    assert json.loads((root / "out" / "sweep" / "report.json").read_text())["contrasts_not_compared"] == {
        "table3_ablation": []}  # every row paired: none left out, and the count is there to say so
