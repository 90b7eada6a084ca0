"""Report tables (the paper's layout: method rows, ours and the paper's as rows of their own) and plots."""
import math
import re

import numpy as np
import pytest

from dbfly.report.render import compact, to_latex, to_markdown, write_report
from dbfly.report.tables import STUDIES, aggregate, display_rows, load_paper_results, study_table, t975

PNG = b"\x89PNG\r\n\x1a\n"


def _split(sr, osr=50.0, ne=20.0, spl=30.0, n=10, ci=None):
    ci = ci or [sr - 5.0, sr + 5.0]
    return {"SR": sr, "OSR": osr, "NE": ne, "SPL": spl, "N": n, "SR_ci": ci, "OSR_ci": [osr - 4, osr + 4],
            "SPL_ci": [spl - 3, spl + 3], "end_reasons": {"stop": n - 1, "collision": 1}}


def _jobs():
    return [
        {"key": "full", "seed": 0, "metrics": {"test": _split(40.0, ne=10.0), "unobject": _split(30.0),
                                                "overall": _split(35.0)}},
        {"key": "full", "seed": 1, "metrics": {"test": _split(60.0, ne=14.0), "unobject": _split(50.0)}},
        {"key": "random", "seed": 0, "metrics": {"test": _split(10.0, ci=[2.5, 20.0], n=8)}},
    ]


def test_aggregate_t_interval_and_bootstrap():
    agg = aggregate(_jobs()).set_index(["key", "split"])
    r = agg.loc[("full", "test")]
    assert r["n_seeds"] == 2 and r["seeds"] == (0, 1) and r["ci_kind"] == "t"
    assert r["N"] == 10 and r["N_total"] == 20
    assert r["end_reasons"] == {"stop": 18, "collision": 2}
    # SR 40 and 60: mean 50, sample sd sqrt((10^2 + 10^2) / 1) = 14.142, se = sd / sqrt(2) = 10,
    # df = 1: t_{0.975,1} = 12.706 -> half-width 127.06, interval [-77.06, 177.06] (not clipped).
    assert r["SR"] == pytest.approx(50.0)
    assert r["SR_sd"] == pytest.approx(math.sqrt(200.0))
    assert r["SR_lo"] == pytest.approx(50.0 - 127.062, abs=1e-3)
    assert r["SR_hi"] == pytest.approx(50.0 + 127.062, abs=1e-3)
    # NE 10 and 14: mean 12, sd = 2.828, se = 2, half-width 12.706 * 2 = 25.41.
    assert r["NE"] == pytest.approx(12.0)
    assert r["NE_hi"] - r["NE"] == pytest.approx(2 * 12.7062, abs=1e-3)
    # one seed: the job's own bootstrap interval; NE has none
    r1 = agg.loc[("random", "test")]
    assert r1["n_seeds"] == 1 and r1["ci_kind"] == "bootstrap" and r1["N"] == 8
    assert (r1["SR"], r1["SR_lo"], r1["SR_hi"]) == (10.0, 2.5, 20.0)
    assert math.isnan(r1["NE_lo"]) and math.isnan(r1["SR_sd"])
    assert ("full", "overall") in agg.index and agg.loc[("full", "overall")]["n_seeds"] == 1
    with pytest.raises(ValueError, match="twice"):
        aggregate(_jobs() + [_jobs()[0]])


def test_t_quantiles():
    assert t975(1) == pytest.approx(12.706, abs=1e-3)
    assert t975(10) == pytest.approx(2.228, abs=1e-3)
    assert t975(30) == pytest.approx(2.042, abs=1e-3)
    assert t975(31) < t975(30) and t975(60) == pytest.approx(2.000, abs=1e-3)
    assert t975(120) == pytest.approx(1.980, abs=1e-3)


def test_paper_results_and_study_rows():
    paper = load_paper_results()
    assert set(paper["table"]) == {"comparison", "ablation", "sampling"}
    for study, rows in STUDIES.items():
        for _, prow, ptable in rows:  # every paper row of every paper study is in the CSV, all three splits
            n = len(paper[(paper["table"] == ptable) & (paper["row"] == prow)])
            assert n == (0 if ptable == "levers" else 3), (study, prow)


def test_learner_levers_study_has_no_paper_cells():
    jobs = _jobs() + [{"key": "full_random_init", "seed": 0, "metrics": {"test": _split(4.0)}}]
    t = study_table("learner_levers", aggregate(jobs), load_paper_results())
    assert list(t.index) == ["Random-init tiny model", "Pretrained tiny base (recipe=plain)", "Pretrained base + 1 DAgger round",
                             "Pretrained base, fine-tuned at lr 1e-3", "Base pretrained with dense grounding",
                             "Conv patch stem + dense grounding base", "Conv patch stem + dense grounding base, lr 1e-3",
                             "Conv + dense base, lr 1e-3, grounding terms in fine-tuning",
                             "Pretrained base, lr 1e-3, grounding terms in fine-tuning",
                             "Conv + dense base, lr 1e-3, target term only", "Conv + dense base, lr 1e-3, dense term only",
                             "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round",
                             "Conv + dense base, lr 1e-3, grounding terms, 2 DAgger rounds",
                             "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, teacher step after a wrong stop",
                             "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, 4x train episodes",
                             "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, 2x samples and flights",
                             "Conv + dense base, lr 1e-3, target term, 1 DAgger round, vision tower frozen",
                             "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, 192 px views",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round",
                             "Conv + dense base pretrained on 8x the worlds, lr 1e-3, grounding terms, 1 DAgger round",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, 2x samples and flights",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, teacher step after a wrong stop",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, decision weight 10",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms (target term 3x), "
                             "1 DAgger round, waypoints to 1 decimal",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, decision weight 2.5",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, direction prior dropout 0.5",
                             "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
                             "waypoints to 1 decimal, mirror augmentation 0.5"]
    assert t.loc["Random-init tiny model", ("test", "SR", "ours")] == 4.0
    assert t.loc["Pretrained tiny base (recipe=plain)", ("test", "SR", "ours")] == pytest.approx(50.0)
    assert t.loc[:, (slice(None), slice(None), "paper")].isna().all().all()
    md = to_markdown(t, "learner_levers")
    assert "No paper counterpart" in md and "(paper)" not in md and "(ours)" not in md
    rows = [ln for ln in md.splitlines() if ln.startswith("| ")][1:]
    assert [ln.split(" | ")[0][2:] for ln in rows] == list(t.index)  # one row per lever, no paper rows
    assert rows[0].split(" | ")[1] == "1" and rows[1].split(" | ")[1] == "2"  # seeds


def test_study_table_paper_beside_ours():
    agg = aggregate(_jobs())
    t = study_table("table2_comparison", agg, load_paper_results())
    assert list(t.index) == ["Random", "Fixed", "Qwen2.5-VL-7B (zero-shot)", "Qwen3-VL-8B (zero-shot)",
                             "TravelUAV-style (ours)", "3DG-VLN-style (ours)", "DBFly"]
    assert t.loc["DBFly", ("test", "SR", "paper")] == 62.50
    assert t.loc["DBFly", ("test", "OSR", "paper")] == 71.05
    assert t.loc["DBFly", ("unobject", "NE", "paper")] == 21.39
    assert t.loc["DBFly", ("unscene", "SPL", "paper")] == 31.24
    assert t.loc["TravelUAV-style (ours)", ("test", "SR", "paper")] == 25.00
    assert t.loc["DBFly", ("test", "SR", "ours")] == pytest.approx(50.0)
    assert t.loc["DBFly", ("test", "n_seeds", "ours")] == 2
    assert t.loc["Random", ("test", "SR", "ours")] == 10.0
    assert t.loc["Random", ("test", "SR", "paper")] == 0.66
    # missing stays missing: no unscene run of ours, no run at all of the baselines
    assert math.isnan(t.loc["DBFly", ("unscene", "SR", "ours")])
    assert t.loc[["Fixed", "Qwen2.5-VL-7B (zero-shot)"], (slice(None), slice(None), "ours")].isna().all().all()
    t3 = study_table("table3_ablation", agg, load_paper_results())
    assert list(t3.index) == ["w/o VGSD", "w/o SMDC", "w/o Corr", "w/o Stop", "DBFly"]
    assert t3.loc["w/o SMDC", ("unobject", "SPL", "paper")] == 10.83
    t4 = study_table("table4_sampling", None, load_paper_results())
    assert list(t4.index) == ["w/o C&V", "w/o C&V&S", "w/o S", "DBFly"]
    assert t4.loc["w/o C&V&S", ("test", "OSR", "paper")] == 59.51
    assert t4.loc[:, (slice(None), slice(None), "ours")].isna().all().all()


def _md_rows(md):
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    return lines[0], {ln.strip("|").split("|")[0].strip(): [c.strip() for c in ln.strip().strip("|").split("|")]
                      for ln in lines[2:]}


def test_compact_numbers():
    assert [compact(v) for v in (8.0, 12.71, 0.04, -0.04, 42.75, 100.0)] == ["8", "12.7", "0", "0", "42.8", "100"]


def test_markdown_in_the_papers_layout():
    t = study_table("table4_sampling", aggregate(_jobs()), load_paper_results())
    md = to_markdown(t, "table4_sampling")
    head, rows = _md_rows(md)
    metrics = [f"{s} {m}" for s in ("Test", "Test UO", "Test US") for m in ("SR ↑", "OSR ↑", "NE ↓", "SPL ↑")]
    assert head == "| " + " | ".join(["Method", "Seeds"] + metrics) + " |"  # 14 columns, not 26
    # per method our row, then the paper's; only DBFly ran
    assert list(rows) == ["w/o C&V (ours)", "w/o C&V (paper)", "w/o C&V&S (ours)", "w/o C&V&S (paper)",
                          "w/o S (ours)", "w/o S (paper)", "DBFly (ours)", "DBFly (paper)"]
    assert all(len(r) == 14 for r in rows.values())
    ours, paper = rows["DBFly (ours)"], rows["DBFly (paper)"]
    # SR 40 and 60 over two seeds: mean 50, sd 14.142, half-width t(0.975, 1) * sd / sqrt(2) = 12.706 * 10
    half = 12.7062 * np.std([40.0, 60.0], ddof=1) / math.sqrt(2)
    assert ours[1] == "2" and ours[2] == f"50 ±{half:.1f}" == "50 ±127.1"
    # NE 10 and 14: mean 12, half-width 12.706 * 2
    assert ours[4] == f"12 ±{12.7062 * np.std([10.0, 14.0], ddof=1) / math.sqrt(2):.1f}" == "12 ±25.4"
    assert ours[10:] == ["–"] * 4  # no Test US run of ours
    assert paper[1] == "" and paper[2] == "62.50" and paper[4] == "16.83"  # the paper's Table 4 DBFly row
    assert rows["w/o C&V&S (paper)"][3] == "59.51" and rows["w/o S (ours)"][1:] == ["–"] * 13
    assert "rows marked (paper): the DBFly paper's Table 4" in md and "not comparable" in md
    assert "Episodes per seed: Test 10, Test UO 10, Test US –." in md

    one = to_markdown(study_table("table2_comparison", aggregate(_jobs()), None), "table2_comparison")
    _, rows2 = _md_rows(one)
    assert rows2["Random (ours)"][1:3] == ["1", "10 [2.5, 20]"]  # single seed: its bootstrap interval
    assert rows2["Random (paper)"][2] == "0.66"
    assert "Qwen2.5-VL-7B (zero-shot) (paper)" in rows2 and "Qwen2.5-VL-7B (zero-shot) (ours)" not in rows2
    assert rows2["TravelUAV-style (ours)"][1] == "–" and rows2["TravelUAV (paper)"][2] == "25.00"
    assert "Random (ours) 8/–/–; DBFly (ours) 10/10/–" in one  # episodes differ between rows
    kinds = [r.source for r in display_rows(study_table("table2_comparison", aggregate(_jobs()), None))]
    assert kinds.count("paper") == 7 and kinds.count("ours") == 6


def test_latex_in_the_papers_layout():
    t = study_table("table4_sampling", aggregate(_jobs()), load_paper_results())
    tex = to_latex(t, "table4_sampling")
    for s in (r"\toprule", r"\midrule", r"\bottomrule", r"\multicolumn{4}{c}{Test}", r"\multicolumn{4}{c}{Test UO}",
              r"\multicolumn{4}{c}{Test US}", r"\cmidrule(lr){3-6}", r"\cmidrule(lr){7-10}", r"\cmidrule(lr){11-14}",
              r"w/o C\&V\&S (paper)", r"\textuparrow", r"\textdownarrow", r"\multirow{2}{*}{Seeds}"):
        assert s in tex, s
    assert tex.index(r"\toprule") < tex.index(r"\midrule") < tex.index(r"\bottomrule")
    body = tex[tex.index(r"\midrule"):tex.index(r"\bottomrule")]
    rows = [ln for ln in body.splitlines() if ln.rstrip().endswith(r"\\")]
    assert len(rows) == 8
    for ln in rows:  # exactly the column separators are unescaped: method, seeds, 3 splits x 4 metrics = 14 columns
        assert len(re.findall(r"(?<!\\)&", ln)) == 13, ln
    # DBFly (ours and the paper's) set apart by a rule, as in the paper
    assert body.count(r"\midrule") == 2 and body.rindex(r"\midrule") < body.index("DBFly (ours)")
    caption = next(ln for ln in tex.splitlines() if ln.startswith(r"\caption"))
    assert re.search(r"(?<!\\)[&%_#]", caption) is None and "–" not in tex
    assert r"50{\scriptsize$\pm$127.1}" in tex and "& 62.50 &" in tex


def test_write_report(tmp_path):
    paths = write_report("table3_ablation", aggregate(_jobs()), load_paper_results(), tmp_path / "reports")
    assert set(paths) == {"md", "tex"}
    assert paths["md"].name == "table3_ablation.md" and paths["tex"].name == "table3_ablation.tex"
    assert "w/o VGSD" in paths["md"].read_text() and r"\begin{tabular}" in paths["tex"].read_text()


def _png_ok(path):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 1024


def test_plots(tmp_path):
    from dbfly.report.plots import plot_label_distribution, plot_sr_spl, plot_trajectories

    agg = aggregate(_jobs())
    assert _png_ok(plot_sr_spl(agg, "table2_comparison", tmp_path / "bars.png"))
    assert _png_ok(plot_sr_spl(agg, None, tmp_path / "bars_all.png"))
    pos = np.array([[0, 0, -20], [4, 1, -20], [8, 3, -21], [10, 6, -22]], float)
    records = [
        {"id": "ep1", "success": True, "end_reason": "stop", "final_distance": 3.0, "positions": pos.tolist(),
         "target": [11, 7, -25], "decisions": [{"action": "forward"}, {"action": "forward_right"}, {"action": "hover"}]},
        {"id": "ep2", "success": False, "end_reason": "collision", "positions": (-pos).tolist(),
         "target": [-20, 0, -20], "decisions": [{"action": None}, {"action": "descend"}]},  # short decisions list
    ]
    assert _png_ok(plot_trajectories(records, tmp_path / "traj.png", max_episodes=6))
    stats = {"_config": {}, "train": {"sampling": {"before": {"forward": 100, "hover": 3, "descend": 0},
                                                   "after": {"forward": 50, "hover": 5, "descend": 0}}}}
    assert _png_ok(plot_label_distribution(stats, tmp_path / "labels.png"))
    with pytest.raises(KeyError):
        plot_label_distribution({"test": {}}, tmp_path / "x.png")


def test_sr_spl_axis_stays_readable():
    from dbfly.report.plots import percent_axis_top, sr_spl_figure

    assert percent_axis_top([0.0, math.nan, None]) == 100.0  # nothing but zeros: the whole percent range
    assert percent_axis_top([2.0, 6.0]) == 10.0  # small values: at least 0-10 %
    assert percent_axis_top([20.0, 34.0]) == 40.0  # 34 * 1.1 = 37.4, up to the next 5
    assert percent_axis_top([50.0, 177.06]) == 100.0  # a t-interval past 100 % is cut at 100

    zero = {"SR": 0.0, "OSR": 10.0, "NE": 40.0, "SPL": 0.0, "N": 50, "SR_ci": [0.0, 0.0], "OSR_ci": [2.0, 18.0],
            "SPL_ci": [0.0, 0.0]}
    jobs = [{"key": k, "seed": 0, "metrics": {"test": dict(zero), "unobject": dict(zero)}} for k in ("full", "wo_vgsd")]
    fig = sr_spl_figure(aggregate(jobs), "table3_ablation")
    for ax, name in zip(fig.axes[:2], ("SR", "SPL")):
        assert ax.get_ylim() == (0.0, 100.0)
        texts = [t.get_text() for t in ax.texts]
        assert f"all {name} values are 0 %" in texts
        assert texts.count("0") == 2 * 2  # each of the 2 runs x 2 splits labelled with its value
    fig = sr_spl_figure(aggregate(_jobs()), "table2_comparison")
    sr = fig.axes[0]
    assert sr.get_ylim() == (0.0, 100.0) and not any("values are 0" in t.get_text() for t in sr.texts)
    assert "50" in [t.get_text() for t in sr.texts] and "10" in [t.get_text() for t in sr.texts]


def test_recipe_line_names_the_rows_training():
    from dbfly.report.render import recipe_note

    table = study_table("table3_ablation", aggregate(_jobs()), load_paper_results())
    same = {"full": "grounded_dagger", "random": "default"}  # random is not a Table 3 row: not named
    md = to_markdown(table, "table3_ablation", same).splitlines()
    assert md[2] == "Recipe of every row: grounded_dagger." and md[4].startswith("| Method")
    assert "Recipe" not in to_markdown(table, "table3_ablation")  # none given: no line
    tex = to_latex(table, "table3_ablation", same)
    assert r"Recipe of every row: grounded\_dagger." in next(ln for ln in tex.splitlines() if ln.startswith(r"\caption"))
    both = {"wo_vgsd": "default", "full": "grounded_dagger"}
    assert recipe_note(both, table.attrs["keys"]) == "Recipes by row: wo_vgsd (default), full (grounded_dagger)."
    # a row run as a job file (a lever, a baseline) is that file on top of the recipe, and the line says how many
    levers = {"full": "plain", "full_decimals1_tw3": "plain", "full_decimals1": "plain"}
    assert recipe_note(levers, list(levers)) == ("Recipe of every row: plain. Rows run as a job (2 of 3) set their "
                                                 "job file's settings on top of their recipe (conf/job/<row>.yaml).")
    assert recipe_note(both, []) == "" and recipe_note(None, table.attrs["keys"]) == ""


def test_the_zero_shot_row_is_named_after_the_model_its_runs_loaded(tmp_path):
    """Table 2's zero-shot row evaluates the run's own base: in the embedded setting the tiny model, which
    must not be shown as "Qwen3-VL-8B"; the paper's Qwen3-VL-8B row stays beside it as (paper)."""
    import json

    from dbfly.report.contrasts import study_contrasts
    from dbfly.report.runs import job_links, jobs_from_dirs

    def job(model):
        return [{"key": "zero_shot", "seed": 0, "model": model, "metrics": {"test": _split(0.0)}},
                {"key": "full", "seed": 0, "model": model, "metrics": {"test": _split(20.0)}}]

    paper = load_paper_results()
    tiny = [r.label for r in display_rows(study_table("table2_comparison", aggregate(job("tiny")), paper))]
    assert "Tiny pretrained base, zero-shot (ours)" in tiny and "Qwen3-VL-8B (zero-shot) (paper)" in tiny
    assert not any(lab.startswith("Qwen3-VL-8B") and "(paper)" not in lab for lab in tiny)
    real = [r.label for r in display_rows(study_table("table2_comparison", aggregate(job("qwen3vl_8b")), paper))]
    assert "Qwen3-VL-8B (zero-shot) (ours)" in real and not any("Tiny" in lab for lab in real)
    # two models under one key are both named, not averaged under one name
    mixed = job("tiny") + [{"key": "zero_shot", "seed": 1, "model": "qwen25vl_7b", "metrics": {"test": _split(0.0)}}]
    assert "Qwen2.5-VL-7B / Tiny pretrained base, zero-shot (ours)" in study_table(
        "table2_comparison", aggregate(mixed), paper).index
    # the model comes from each run's config.json, and the run links and contrasts use the same label
    for key in ("zero_shot", "full"):
        d = tmp_path / key
        (d / "records").mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"job_name": key, "seed": 0, "model": {"name": "tiny"}}))
        (d / "metrics.json").write_text(json.dumps({"test": _split(0.0)}))
        (d / "records" / "test.jsonl").write_text(json.dumps({"id": "e1", "success": key == "full", "spl": 0.0}) + "\n")
    jobs, _ = jobs_from_dirs([tmp_path / "zero_shot", tmp_path / "full"])
    assert {j["key"]: j["model"] for j in jobs} == {"zero_shot": "tiny", "full": "tiny"}
    assert [lk["method"] for lk in job_links(jobs, "table2_comparison")][0] == "Tiny pretrained base, zero-shot (ours)"
    assert [c["method"] for c in study_contrasts("table2_comparison", jobs, n_boot=10)] == [
        "Tiny pretrained base, zero-shot (ours)"]
