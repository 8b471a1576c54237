"""bench/reducer_cost.py: the rule that picks a shipped model's default reduction."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("reducer_cost", ROOT / "bench" / "reducer_cost.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row(select, n, ade, fde, s):
    return {"select": select, "samples": n, "steps": 20, "ade": ade, "fde": fde, "seconds_per_agent": s}


def test_choose_takes_the_cheapest_row_within_one_percent_of_both_bests():
    choose = _module().choose
    rows = [row("kmeans", 200, 8.0, 13.0, 0.27), row("learned", 200, 7.0, 11.0, 0.28),
            row("learned", 50, 7.05, 11.1, 0.07), row("learned", 20, 7.5, 11.5, 0.03)]
    chosen = choose(rows)
    assert (chosen["select"], chosen["samples"]) == ("learned", 50)  # 0.7% and 0.9% above: within 1%
    assert "1.00%" in chosen["rule"]
    assert choose(rows, tolerance=0.001)["samples"] == 200


def test_choose_widens_the_gap_when_no_row_is_near_both_bests():
    choose = _module().choose
    rows = [row("a", 200, 7.0, 12.0, 0.3), row("b", 200, 8.0, 11.0, 0.3), row("c", 50, 7.3, 11.4, 0.1)]
    chosen = choose(rows)
    assert chosen["select"] == "c" and "4.29%" in chosen["rule"]  # the row nearest both (ADE +4.3%, FDE +3.6%)


def test_the_learned_setting_is_the_rule_among_the_learned_rows_alone():
    choices = _module().choices
    rows = [row("kmeans", 200, 0.96, 1.77, 0.28), row("learned", 200, 0.986, 1.736, 0.28),
            row("learned", 100, 0.992, 1.750, 0.14), row("learned", 50, 0.998, 1.759, 0.07)]
    out = choices(rows)
    assert out["chosen"]["select"] == "kmeans"  # no row within 1% of both bests: the widened rule
    assert (out["chosen_learned"]["select"], out["chosen_learned"]["samples"]) == ("learned", 100)
    assert "chosen_learned" not in choices([r for r in rows if r["select"] == "kmeans"])
