"""bench/write_results.py: the accuracy issue's targets table, built from results files."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "write_results.py"


@pytest.fixture()
def wr(tmp_path, monkeypatch):
    """The script as a module, reading results from an empty docs/results under tmp_path."""
    spec = importlib.util.spec_from_file_location("write_results", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs" / "results").mkdir(parents=True)
    monkeypatch.setattr(module, "RES", tmp_path / "docs" / "results")
    return module


def _result(wr, name, unit, horizons, agents=10, recon=None):
    body = {"unit": unit, "num_agents": agents,
            "horizons": {h: {"ade": a, "fde": f} for h, (a, f) in horizons.items()}, "extra": {}}
    if recon is not None:
        body["extra"]["reconstruction"] = {"recon_ade": recon}
    (wr.RES / f"{name}.json").write_text(json.dumps(body))


def _log(folder, cpu_seconds):
    Path(folder).mkdir(parents=True)
    rows = [{"epoch": i + 1, "seconds": s, "cpu_seconds": s} for i, s in enumerate(cpu_seconds)]
    (Path(folder) / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def _row(lines, start):
    return next(line for line in lines if line.startswith(f"| {start}"))


def test_met_and_missed_targets_with_the_miss_in_units_and_percent(wr):
    _result(wr, "sdd_lrvq_kmeans", "px", {"4.8": (8.0, 12.0)}, recon=3.78)
    _result(wr, "nfl_lrvq_kmeans", "m", {"1.0": (0.2, 0.3), "3.2": (1.2, 1.8)}, recon=0.29)
    lines = wr.targets_section()
    assert "missed by 0.28 px** (8.0%)" in _row(lines, "SDD stage-1")
    assert _row(lines, "NFL stage-1").endswith("| met |")
    sdd = _row(lines, "SDD ADE20")
    assert "ADE20 **missed by 0.14 px**" in sdd and "FDE20" not in sdd.split("|")[-2]  # FDE20 12.0 <= 12.68
    nfl = _row(lines, "NFL ADE20")
    assert "| 1.20/1.80 |" in nfl and "ADE20 **missed by 0.10 m**" in nfl
    assert not any("nba-cle" in line for line in lines)  # no results file, no row
    assert not any("ETH/UCY" in line or "SDD training" in line for line in lines)  # no scenes, no logs
    assert wr.SDD_MISSED in lines  # what was tried and the next lever, where an SDD target is missed
    _result(wr, "sdd_lrvq_kmeans", "px", {"4.8": (7.8, 12.0)}, recon=3.4)
    assert wr.SDD_MISSED not in wr.targets_section()  # the NFL miss alone does not bring the SDD text


def test_ethucy_rows_need_every_scene_scored_with_its_baseline(wr):
    for i, s in enumerate(wr.ETHUCY):
        _result(wr, f"ethucy-{s}_lrvq_kmeans", "m", {"4.8": (0.2 + 0.01 * i, 0.4)})
        _result(wr, f"baseline_ethucy-{s}_cv-sampled", "m", {"4.8": (0.3, 0.5 if s != "zara2" else 0.42)})
    lines = wr.targets_section()
    assert "| 0.220/0.400 | met |" in _row(lines, "ETH/UCY five-scene")
    worst = _row(lines, "ETH/UCY every scene")  # zara2: 0.40 against 0.42 is 4.8% below, not 10%
    assert "worst: zara2" in worst and worst.endswith("**missed** (zara2) |")
    (wr.RES / "baseline_ethucy-hotel_cv-sampled.json").unlink()
    assert not any("ETH/UCY" in line for line in wr.targets_section())


def test_sdd_budget_sums_the_chain_logs_and_the_lost_stage(wr):
    for folder in wr.SDD_CHAIN_LOGS:
        _log(folder, [300.0, 300.0])  # 10 CPU-min each
    row = _row(wr.targets_section(), "SDD training")
    total = sum(wr.SDD_CHAIN_LOST.values()) + 10 * len(wr.SDD_CHAIN_LOGS)
    assert total <= wr.SDD_BUDGET_MIN and f"| {total:.1f} | met |" in row
    _log("docs/logs/more/prior", [wr.SDD_BUDGET_MIN * 60.0])
    wr.SDD_CHAIN_LOGS = (*wr.SDD_CHAIN_LOGS, "docs/logs/more/prior")
    assert _row(wr.targets_section(), "SDD training").endswith("| **over** |")
    (Path(wr.SDD_CHAIN_LOGS[0]) / "log.jsonl").write_text(json.dumps({"epoch": 1, "seconds": 5.0}) + "\n")
    assert not any("SDD training" in line for line in wr.targets_section())  # a log without CPU times


# ----------------------------------------------------------------- the README's table

ROOT = SCRIPT.parents[1]


def _scored(wr, name, dataset, h, ade, fde, limit=None, **params):
    body = {"dataset": dataset, "unit": "px", "k": 20, "num_agents": 1234,
            "horizons": {h: {"ade": ade, "fde": fde}},
            "extra": {"limit": limit, "params": {"samples": 200, "select": "kmeans", "steps": 20, **params}}}
    (wr.RES / f"{name}.json").write_text(json.dumps(body))


def test_readme_table_has_a_row_per_scored_entry_with_the_published_rows_beside_it(wr):
    _scored(wr, "sdd_lrvq_kmeans", "sdd", "4.8", 8.2157, 13.6846, temperature=0.8)
    _scored(wr, "baseline_sdd_cv-sampled", "sdd", "4.8", 11.47, 20.88)
    lines = wr.readme_table()
    assert len(lines) == 3  # header, rule, the one entry with a results file
    row = lines[2]
    assert row.startswith("| SDD (px, 4.8 s) | 1,234 | **8.22 / 13.68** | 200 -> 20 kmeans, 20 steps, T 0.8 | "
                          "8.22 / 13.68 | - | 11.47 / 20.88 |")  # no validation table here: the default is k-means
    assert "*7.86 / 12.68*" in row and "*7.03 / 10.65* (PPT)" in row
    _scored(wr, "sdd_lrvq_learned", "sdd", "4.8", 8.0, 13.0, select="learned", steps=10)
    row = wr.readme_table()[2]  # the learned reducer beside the default, with its N and steps
    assert row.startswith("| SDD (px, 4.8 s) | 1,234 | **8.22 / 13.68** |") and "| 8.00 / 13.00 (N 200, 10 steps) |" in row
    table = wr.TABLE = Path("sample_steps.json")  # validation chose the reducer: it is the default
    table.write_text(json.dumps({"models": {"sdd": {"steps": 10, "select": "learned"}}}))
    row = wr.readme_table()[2]
    assert row.startswith("| SDD (px, 4.8 s) | 1,234 | **8.00 / 13.00** | 200 -> 20 learned, 10 steps | 8.22 / 13.68 |")
    _scored(wr, "sdd_lrvq_learned", "sdd", "4.8", 8.0, 13.0, limit=40)
    with pytest.raises(ValueError, match="first 40 scenes only"):
        wr.readme_table()


def test_replace_between_markers(wr):
    text = "a\n<!-- t:start -->\nold\n<!-- t:end -->\nb\n"
    assert wr.replace_between(text, "t", ["new", "rows"]) == "a\n<!-- t:start -->\nnew\nrows\n<!-- t:end -->\nb\n"
    with pytest.raises(ValueError, match="no <!-- u:start -->"):
        wr.replace_between(text, "u", [])


@pytest.fixture()
def real_wr(monkeypatch):
    """The script reading the repository's own results files."""
    spec = importlib.util.spec_from_file_location("write_results", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.chdir(ROOT)
    return module


def test_readme_table_and_times_are_up_to_date(real_wr):
    """README.md holds what bench/write_results.py writes from docs/results (rerun it after a new results file)."""
    readme = (ROOT / "README.md").read_text()
    assert real_wr.replace_between(real_wr.replace_between(readme, "results-table", real_wr.readme_table()),
                                   "times", real_wr.readme_times()) == readme


def test_the_main_command_prints_the_readme_sdd_row(real_wr):
    """The README's first command runs the shipped SDD model with its shipped defaults on the whole
    test split, so its output is the table's SDD row: the row's results file must be that run."""
    import re

    from lrvq.checkpoints import resolve_checkpoint, validated_sampling

    readme = (ROOT / "README.md").read_text()
    main = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)[0]
    evaluate = re.search(r"lrvq evaluate ([^&]*)", main).group(1).split()
    assert evaluate == ["--checkpoint", "sdd", "--output", "results/sdd.json"]  # defaults only: no --steps etc.
    label, key, h, _ = real_wr.README_ROWS[0]
    assert key == "sdd"
    r = real_wr.load(real_wr.default_name(key))
    params, defaults = r["extra"]["params"], validated_sampling(resolve_checkpoint("sdd"))
    assert r["extra"]["checkpoint"] == "sdd" and not r["extra"].get("limit") and r["split"] == "test"
    assert (params["samples"], params["select"], r["k"]) == (defaults.get("samples", 200), defaults.get("select", "kmeans"), 20)
    assert params["steps"] == defaults["steps"] and params.get("temperature", 1.0) == defaults.get("temperature", 1.0)
    assert params.get("kmeans_time_weight", 0.0) == defaults.get("kmeans_time_weight", 0.0)
    ade, fde = r["horizons"][h]["ade"], r["horizons"][h]["fde"]
    row = next(line for line in readme.splitlines() if line.startswith(f"| {label} |"))
    assert f"**{ade:.2f} / {fde:.2f}**" in row


def test_readme_is_a_page(real_wr):
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150


def test_reducer_summary_compares_the_learned_and_kmeans_rows_and_names_the_default(wr):
    folder = Path("docs/logs/nfl-reducer-attend/reducer")
    folder.mkdir(parents=True)
    rows = [{"epoch": 1, "val_score": 3.0, "val_ade": 1.0, "val_fde": 2.0, "val_kmeans_ade": 1.0, "val_kmeans_fde": 2.0},
            {"epoch": 2, "val_score": 2.7, "val_ade": 0.9, "val_fde": 1.8, "val_kmeans_ade": 1.0, "val_kmeans_fde": 2.0}]
    (folder / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    _scored(wr, "nfl_lrvq_kmeans", "nfl", "3.2", 1.0, 2.0)
    _scored(wr, "nfl_lrvq_learned", "nfl", "3.2", 0.9, 1.5, select="learned", samples=100)
    lines = wr.reducer_summary()
    row = _row(lines, "nfl")
    assert "| -10.0% / -10.0% (epoch 2 of 2) |" in row and "| 0.90/1.50 (N 100, 20 steps) | 1.00/2.00 |" in row
    assert row.endswith("| -10.0% / -25.0% | kmeans |")  # no validation table here: k-means is the default
    assert not any(line.startswith("| sdd") for line in lines)  # no log, no row


def test_a_scene_coherent_row_shows_its_collision_rate_beside_the_truths(wr):
    body = {"unit": "m", "horizons": {"4.8": {"ade": 0.2, "fde": 0.4, "joint_ade": 0.3, "joint_fde": 0.6,
                                               "collision_rate": 0.041, "truth_collision_rate": 0.009}},
            "extra": {"collision_threshold": 0.1, "coherent": True}}
    assert wr.collisions(body, "4.8") == "4.1% (truth 0.9%)"
    assert "closer than 0.1 m" in wr.collision_note([("scene k-means", body)])
    older = {"unit": "m", "horizons": {"4.8": {"ade": 0.2, "fde": 0.4}}, "extra": {}}  # scored before the rate existed
    assert wr.collisions(older, "4.8") == "-" and wr.collision_note([("k-means", older)]) == ""
    assert wr.collision_note([("scene k-means", body)]).endswith("`-`: not scene-coherent.")
    unrated = {**older, "extra": {"coherent": True}}  # a scene-coherent row scored before the rate existed
    assert wr.collision_note([("a", body), ("b", unrated)]).endswith("or scored before the rate was recorded.")
