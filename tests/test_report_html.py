"""`dbfly-report`'s index.html, loaded in a real headless Chromium (Debian's, driven by Playwright
through ``executable_path``; no browser download): what a reader sees of the table, the plots,
the MLflow run ids and the Rerun commands.

Skipped where /usr/bin/chromium (or ``$DBFLY_CHROMIUM``) or the playwright package is missing,
unless ``DBFLY_REQUIRE_BROWSER=1`` (set by .ci/run, which installs chromium), where it fails.
"""
import glob
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("DBFLY_CHROMIUM", "/usr/bin/chromium")
# as root on a machine without network: no sandbox, no background connections
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]
RUN = {("full", 0): "a" * 32, ("full", 1): "b" * 32}  # ("random", 0) logged no run id
PARENT = "c" * 32


def _browser_or_skip():
    why = None
    if not Path(CHROMIUM).is_file():
        why = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            why = "the playwright package is not installed (pip install -e '.[dev]')"
    if why:
        if os.environ.get("DBFLY_REQUIRE_BROWSER") == "1":
            pytest.fail(why)
        pytest.skip(why)


def _split(sr, ne, n=10, ci=None):
    return {"SR": sr, "OSR": sr + 10, "NE": ne, "SPL": sr / 2, "N": n, "SR_ci": ci or [max(0.0, sr - 5), sr + 5],
            "OSR_ci": [sr, sr + 20], "SPL_ci": [0.0, sr], "end_reasons": {"stop": n}}


def _job(sweep: Path, i: int, key: str, seed: int, metrics: dict, recordings: bool = True, recipe=None) -> Path:
    d = sweep / f"{i}_{key}_seed{seed}"
    (d / "records").mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"job_name": key, "seed": seed} | ({"recipe_name": recipe} if recipe else {})))
    (d / "metrics.json").write_text(json.dumps(metrics))
    pos = [[0, 0, -20], [5, 2, -20], [9, 5, -21]]
    recs = [{"id": f"test-{k:05d}", "success": k == 0, "end_reason": "stop", "final_distance": 4.0 + k, "positions": pos,
             "target": [12, 6, -22], "decisions": [{"action": "forward"}, {"action": "forward_right"}]} for k in range(2)]
    (d / "records" / "test.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    if recordings:
        for split in ("test", "unobject"):
            (d / "recordings" / split).mkdir(parents=True)
            (d / "recordings" / split / f"{split}-00000.rrd").write_bytes(b"RRF2fake")
    if (key, seed) in RUN:
        (d / "train.log").write_text(f"[x][dbfly.tracking][INFO] - MLflow run {RUN[(key, seed)]} (parent {PARENT}) "
                                     "at sqlite:////tmp/logs/mlflow.db\n")
    return d


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    sweep = root / "sweep"
    _job(sweep, 0, "full", 0, {"test": _split(40.0, 10.0), "unobject": _split(30.0, 20.0)}, recipe="grounded_dagger")
    _job(sweep, 1, "full", 1, {"test": _split(60.0, 14.0), "unobject": _split(50.0, 22.0)}, recipe="grounded_dagger")
    _job(sweep, 2, "random", 0, {"test": _split(0.0, 50.0, n=8, ci=[0.0, 0.0])}, recordings=False)
    (sweep / "mlflow_parent_run_id").write_text(PARENT + "\n")
    env = dict(os.environ, DBFLY_ROOT=str(root), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.report", f"report.sweep_dir={sweep}", f"report.out_dir={root / 'out'}",
                        "report.studies=[table2_comparison]", f"hydra.run.dir={root / 'run'}", "tracking=none"],
                       capture_output=True, text=True, cwd=root, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return root


def test_index_html_is_self_contained(report):
    page = (report / "out" / "table2_comparison" / "index.html").read_text()
    assert "<script" not in page and "http://" not in page and "https://" not in page
    assert page.count('src="data:image/png;base64,') == 2  # SR/SPL bars and the study's trajectories
    # each row's training recipe from its runs' config.json (none recorded: the model's default)
    # random is a job file (conf/job/random.yaml), full a variant: 1 of the 2 rows is run as a job
    line = ("Recipes by row: random (default), full (grounded_dagger). Rows run as a job (1 of 2) set their job file's "
            "settings on top of their recipe (conf/job/<row>.yaml).")
    escaped = line.replace("'", "&#x27;").replace("<", "&lt;").replace(">", "&gt;")  # the page's HTML text
    assert f'<p class="recipe">{escaped}</p>' in page
    assert line in (report / "out" / "table2_comparison" / "table2_comparison.md").read_text()
    assert json.loads((report / "out" / "sweep" / "report.json").read_text())["recipes"] == {
        "full": "grounded_dagger", "random": "default"}


def test_a_row_mixing_recipes_is_refused(tmp_path):
    sweep = tmp_path / "sweep"  # seed 0 of full under the default recipe, seed 1 under recipe=grounded_dagger
    _job(sweep, 0, "full", 0, {"test": _split(40.0, 10.0)}, recordings=False)
    _job(sweep, 1, "full", 1, {"test": _split(60.0, 14.0)}, recordings=False, recipe="grounded_dagger")
    _job(sweep, 2, "random", 0, {"test": _split(0.0, 50.0)}, recordings=False, recipe="grounded_dagger")
    env = dict(os.environ, DBFLY_ROOT=str(tmp_path), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.report", f"report.sweep_dir={sweep}", f"report.out_dir={tmp_path / 'out'}",
                        f"hydra.run.dir={tmp_path / 'run'}", "tracking=none"], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode != 0 and not (tmp_path / "out").exists()
    err = r.stderr
    assert "full: recipe default (1 runs" in err and "recipe grounded_dagger (1 runs" in err and "0_full_seed0" in err
    assert "random" not in err.split("would average different trainings:")[1].split(". Give")[0]  # one recipe: fine


def test_index_html_in_a_headless_browser(report):
    _browser_or_skip()
    from playwright.sync_api import sync_playwright

    page_file = report / "out" / "table2_comparison" / "index.html"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            requests = []
            page.on("request", lambda req: requests.append(req.url))
            page.goto(page_file.as_uri(), wait_until="load")
            seen = _what_a_reader_sees(page)
        finally:
            browser.close()
    # nothing but the page itself and its inline images was fetched
    assert all(u.startswith(("file://", "data:")) for u in requests), requests

    assert seen["h1"] == "Table 2: Comparison with baseline methods"
    assert seen["head"][0] == ["Method", "Seeds", "Test", "Test UO", "Test US"]
    assert seen["head"][1] == ["SR ↑", "OSR ↑", "NE ↓", "SPL ↑"] * 3
    rows = {r[0]: r for r in seen["rows"]}
    assert [r[0] for r in seen["rows"]] == [
        "Random (ours)", "Random (paper)", "Fixed (ours)", "Fixed (paper)", "Qwen2.5-VL-7B (zero-shot) (paper)",
        "Qwen3-VL-8B (zero-shot) (ours)", "Qwen3-VL-8B (zero-shot) (paper)", "TravelUAV-style (ours)", "TravelUAV (paper)",
        "3DG-VLN-style (ours)", "3DG-VLN (paper)", "DBFly (ours)", "DBFly (paper)"]
    # DBFly over seeds 0 and 1: Test SR 40 and 60 -> 50 ± t(0.975, 1) * sd / sqrt(2); NE 10 and 14 -> 12 ± ...
    half = lambda a, b: 12.7062 * np.std([a, b], ddof=1) / math.sqrt(2)  # noqa: E731
    dbfly = rows["DBFly (ours)"]
    assert dbfly[1] == "2"
    assert dbfly[2] == f"50 ±{half(40, 60):.1f}" and dbfly[4] == f"12 ±{half(10, 14):.1f}"
    assert dbfly[6] == f"40 ±{half(30, 50):.1f}" and dbfly[10:] == ["–"] * 4  # Test UO ran, Test US did not
    assert rows["DBFly (paper)"][1:6] == ["", "62.50", "71.05", "16.83", "42.37"]  # the paper's Table 2
    assert rows["Random (ours)"][1:5] == ["1", "0 [0, 0]", "10 [0, 20]", "50"]  # one seed: bootstrap intervals
    assert rows["Fixed (ours)"][1:] == ["–"] * 13  # not in this sweep
    assert seen["paper_style"] == ["italic"] * 7 and seen["ours_style"] == ["normal"] * 6
    assert "rows marked (paper)" in seen["legend"] and "Episodes per seed (Test/UO/US): Random (ours) 8/–/–" in seen["legend"]

    assert len(seen["images"]) == 2
    for img in seen["images"]:  # decoded: a real picture, shown at a readable size
        assert img["complete"] and img["naturalWidth"] > 400 and img["naturalHeight"] > 200, img
        assert img["width"] > 300 and img["visible"], img

    # the MLflow runs and, per job, the command that opens its recordings in the Rerun viewer
    assert PARENT in seen["runs"] and "mlflow ui --backend-store-uri sqlite:////tmp/logs/mlflow.db" in seen["runs"]
    jobs = seen["jobs"]
    assert [(j[0], j[1], j[2]) for j in jobs] == [("Random", "random", "0"), ("DBFly", "full", "0"), ("DBFly", "full", "1")]
    assert [j[4] for j in jobs] == ["–", RUN[("full", 0)], RUN[("full", 1)]]
    assert jobs[0][5] == ["no recordings"]
    for j, d in zip(jobs[1:], ("sweep/0_full_seed0", "sweep/1_full_seed1")):
        assert j[3] == [d]
        assert j[5] == [f"rerun {d}/recordings/test/*.rrd", f"rerun {d}/recordings/unobject/*.rrd"]
        for cmd in j[5]:  # run from the report's root, each command's pattern names the job's recordings
            assert [Path(f).name for f in glob.glob(str(report / cmd.split(" ", 1)[1]))] == [
                f"{cmd.split('/recordings/')[1].split('/')[0]}-00000.rrd"]


def _what_a_reader_sees(page) -> dict:
    text = lambda loc: [x.strip() for x in loc.all_inner_texts()]  # noqa: E731
    table = page.locator("#results")
    assert table.is_visible()
    heads = [text(tr.locator("th")) for tr in table.locator("thead tr").all()]
    rows = [text(tr.locator("td")) for tr in table.locator("tbody tr").all()]
    style = "el => getComputedStyle(el).fontStyle"
    paper = [td.evaluate(style) for td in page.locator("#results tr.paper td.method").all()]
    ours = [td.evaluate(style) for td in page.locator("#results tr.ours td.method").all()]
    images = []
    for img in page.locator("img").all():
        img.scroll_into_view_if_needed()
        info = img.evaluate("el => ({complete: el.complete, naturalWidth: el.naturalWidth, "
                            "naturalHeight: el.naturalHeight, width: el.getBoundingClientRect().width})")
        images.append(dict(info, visible=img.is_visible()))
    jobs = []
    for tr in page.locator("#jobs tbody tr").all():
        tds = tr.locator("td").all()
        jobs.append([tds[0].inner_text().strip(), tds[1].inner_text().strip(), tds[2].inner_text().strip(),
                     text(tds[3].locator("code")), tds[4].inner_text().strip(),
                     text(tds[5].locator("code")) or [tds[5].inner_text().strip()]])
    return {"h1": page.locator("h1").inner_text().strip(), "head": heads, "rows": rows, "paper_style": paper,
            "ours_style": ours, "legend": page.locator("p.legend").inner_text(), "images": images,
            "runs": page.locator("body").inner_text(), "jobs": jobs}
