"""Write the manual's numbers from the results files, so every number in them has a source:

- README.md: the results table (between ``<!-- results-table:start -->`` and ``:end -->``, one row
  per entry of ``README_ROWS`` below) and the measured times of its two commands (between
  ``<!-- times:start -->`` and ``:end -->``, from docs/results/readme_times.json, written by
  bench/time_readme_commands.py);
- docs/RESULTS.md: every dataset's table, with the commands that make it and its plot;
- docs/BENCHMARKS.md: the speed figures (bench/results/*.json, the evaluations' own timings);
- docs/study/TARGETS.md: where the accuracy issue's targets stand.

Sources: docs/results/*.json (written by `lrvq evaluate ... --output`, bench/rescore_all.py and
`lrvq fit`), docs/results/*_training.json (budgets, summarised from run logs by this script with
--summarise-runs), bench/results/*.json (speed) and docs/ablation_*.md (bench/ablation.py).

    python bench/write_results.py [--summarise-runs]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RES = Path("docs/results")
ETHUCY = ("eth", "hotel", "univ", "zara1", "zara2")


def cv_frame_run(scene: str) -> tuple[str, str]:
    """Rules 40-41's ETH/UCY recipe (the constant-velocity residual frame, 40 + 20 epochs): log folder, fit config."""
    return (f"docs/logs/ethucy-{scene}-r3", f"configs/ethucy-cpu.yaml data.dataset=ethucy:{scene} "
            "train.ema_warmup=true prior.ema_warmup=true model.cv_frame=true")


RUNS = {  # results name -> (run folder, or {stage: run folder} when the stages come from two runs; config)
    # stage 1: the 300-epoch one of runs/sdd-video-scale (48.4 CPU-min; log lost with an older machine) restarted
    # three times from its weights (`--init sdd` named the sdd shipped then; 37.6 CPU-min, docs/logs/sdd-c200-lr1e3,
    # then 33.4, docs/logs/sdd-c400-lr1e3, then the log's budget, docs/logs/sdd-c600-lr1e3); stage 2: 300 epochs
    # with prior.aux_weight=1 on it (docs/logs/sdd-c600-aux1-p300)
    "sdd": ({"vqvae": "docs/logs/sdd-c600-lr1e3", "prior": "docs/logs/sdd-c600-aux1-p300"},
            "configs/sdd-cpu.yaml data.val_by=video train.epochs=300 "
            "\"train.scale_range=[0.75,1.33]\" train.out_dir=runs/sdd-video-scale` (stage 1: 300 epochs, 48.4 CPU-min), "
            "then `lrvq train vqvae --init sdd --config configs/sdd-cpu.yaml "
            "data.val_by=video train.epochs=200 train.lr=1e-3 \"train.scale_range=[0.75,1.33]\" "
            "train.out_dir=runs/sdd-c200-lr1e3` (37.6 CPU-min), then the same with `--init "
            "runs/sdd-c200-lr1e3/vqvae/best.safetensors train.out_dir=runs/sdd-c400-lr1e3` (33.4 CPU-min), then again with "
            "`--init runs/sdd-c400-lr1e3/vqvae/best.safetensors train.out_dir=runs/sdd-c600-lr1e3` (the stage 1 below) and "
            "`lrvq train prior --vqvae runs/sdd-c600-lr1e3/vqvae/best.safetensors --config configs/sdd-cpu.yaml "
            "data.val_by=video \"prior.scale_range=[0.75,1.33]\" prior.rotation_deg=180 prior.aux_weight=1.0 "
            "prior.epochs=300 --out runs/sdd-c600-aux1-p300/prior"),
    # stage 1: the 240-epoch one of runs/nfl-cpu240 (87.9 CPU-min; log lost with an older machine) trained 120
    # epochs more from its weights (37.7 CPU-min, docs/logs/nfl-init120), then 200 more (the log's budget); stage 2:
    # 90 epochs on it; both logs in docs/logs/nfl-c200-lr1e3
    "nfl": ("docs/logs/nfl-c200-lr1e3", "configs/nfl-cpu.yaml` (stage 1: 240 epochs, 87.9 CPU-min), then `lrvq train vqvae "
            "--init runs/nfl-cpu240/vqvae/best.safetensors --config configs/nfl-cpu.yaml train.epochs=120 train.lr=3e-4 "
            "train.out_dir=runs/nfl-init120` (37.7 CPU-min), then `lrvq train vqvae --init runs/nfl-init120/vqvae/best.safetensors "
            "--config configs/nfl-cpu.yaml train.epochs=200 train.lr=1e-3 train.out_dir=runs/nfl-c200-lr1e3` (the stage 1 below) "
            "and `lrvq train prior --vqvae runs/nfl-c200-lr1e3/vqvae/best.safetensors --config configs/nfl-cpu.yaml "
            "train.out_dir=runs/nfl-c200-lr1e3"),
    # stage 1: the 240-epoch one of docs/logs/nba-cle-video240 (86.6 CPU-min) trained 150 epochs more from its
    # weights (docs/logs/nba-cle-c150-lr1e3, the log's budget); stage 2 with prior.aux_weight=1 on it
    # trained 180 epochs (38.1 CPU-min, docs/logs/nba-cle-c150-aux1-p180), then 180 more from its weights
    # (docs/logs/nba-cle-p180-init, the log's budget; sampled at temperature 0.8)
    "nba-cle": ({"vqvae": "docs/logs/nba-cle-c150-lr1e3", "prior": "docs/logs/nba-cle-p180-init"},
                "configs/nba-cle-cpu.yaml` (stage 1: 240 epochs, 86.6 CPU-min), then `lrvq train vqvae --init "
                "runs/nba-cle-video240/vqvae/best.safetensors --config configs/nba-cle-cpu.yaml train.epochs=150 "
                "train.lr=1e-3 train.out_dir=runs/nba-cle-c150-lr1e3` (the stage 1 below) and `lrvq train prior --vqvae "
                "runs/nba-cle-c150-lr1e3/vqvae/best.safetensors --config configs/nba-cle-cpu.yaml prior.aux_weight=1.0 "
                "prior.epochs=180 train.out_dir=runs/nba-cle-c150-aux1-p180` (38.1 CPU-min), then `lrvq train prior --vqvae "
                "runs/nba-cle-c150-lr1e3/vqvae/best.safetensors --init runs/nba-cle-c150-aux1-p180/prior/best.safetensors "
                "--config configs/nba-cle-cpu.yaml prior.aux_weight=1.0 prior.epochs=180 --out runs/nba-cle-p180-init/prior"),
    # rule 40 (docs/study/RECIPE_STUDY.md): the constant-velocity residual frame, chosen by leave-one-location-out folds
    "ethucy-eth": cv_frame_run("eth"),
    # rule 41: the same, chosen by holding zara's other recordings out of zara1's training data
    "ethucy-zara1": cv_frame_run("zara1"),
    # the shipped stage 1 (runs/ethucy-hotel-cpu) trained 40 epochs more from its weights (docs/logs/ethucy-hotel-c40,
    # the log's budget), then a fresh 20-epoch stage 2 with prior.aux_weight=1 on it (docs/study/RECIPE_STUDY.md, rule 33)
    "ethucy-hotel": ({"vqvae": "docs/logs/ethucy-hotel-c40", "prior": "docs/logs/ethucy-hotel-c40"},
                     "configs/ethucy-cpu.yaml data.dataset=ethucy:hotel train.ema_warmup=true prior.ema_warmup=true train.threads=2` "
                     "(stage 1: 40 epochs, 26.4 CPU-min), then `lrvq train vqvae --init <that model: the ethucy-hotel file of commit 52d7235> --config configs/ethucy-cpu.yaml "
                     "data.dataset=ethucy:hotel train.epochs=40 train.lr=1e-3 train.ema_warmup=true prior.ema_warmup=true "
                     "train.out_dir=runs/ethucy-hotel-c40` (the stage 1 below) and `lrvq train prior --vqvae "
                     "runs/ethucy-hotel-c40/vqvae/best.safetensors --config configs/ethucy-cpu.yaml data.dataset=ethucy:hotel "
                     "train.ema_warmup=true prior.ema_warmup=true prior.aux_weight=1.0 --out runs/ethucy-hotel-c40/prior"),
    # rule 41 (docs/study/RECIPE_STUDY.md): rule 40's recipe, chosen by holding univ's place out of its own training data
    "ethucy-univ": cv_frame_run("univ"),
    # stage 1 of docs/logs/ethucy-zara2-cpu80, stage 2 (60 epochs) of docs/logs/ethucy-zara2-cpu80-p60
    "ethucy-zara2": ({"vqvae": "docs/logs/ethucy-zara2-cpu80", "prior": "docs/logs/ethucy-zara2-cpu80-p60"},
                     "configs/ethucy-cpu.yaml data.dataset=ethucy:zara2 train.epochs=80 train.ema_warmup=true "
                     "prior.ema_warmup=true prior.epochs=60"),
}
MART_ETHUCY = {"eth": (0.35, 0.47), "hotel": (0.14, 0.22), "univ": (0.25, 0.45), "zara1": (0.17, 0.29),
               "zara2": (0.13, 0.22)}  # published (ANCHORS.md), full test splits
PUBLISHED = {  # from ../shared/ANCHORS.md: published, per-agent best-of-20
    "sdd": [("LRVQ (paper)", {"4.8": (7.86, 12.68)}), ("MID (reproduced by LRVQ)", {"4.8": (9.73, 15.32)}),
            ("PECNet", {"4.8": (9.96, 15.88)}), ("Y-net", {"4.8": (7.85, 11.85)}), ("PPT", {"4.8": (7.03, 10.65)})],
    "nfl": [("LRVQ (paper, 2017 season only)", {"1.0": (0.23, 0.35), "2.0": (0.53, 0.92), "3.2": (0.98, 1.68)}),
            ("MID", {"1.0": (0.30, 0.58), "2.0": (0.71, 1.31), "3.2": (1.14, 1.92)})],
}


def stage_folder(name: str, stage: str) -> str:
    """The run folder holding one stage's log of a trained model (RUNS)."""
    folder = RUNS[name][0]
    return folder[stage] if isinstance(folder, dict) else folder


def load(name: str) -> dict | None:
    path = RES / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


TABLE = Path("src/lrvq/weights/sample_steps.json")  # the shipped models' validated defaults


def default_select(key: str) -> str:
    """The reduction a shipped model uses by default: its validation entry's ``select``, else k-means."""
    entry = json.loads(TABLE.read_text())["models"].get(key, {}) if TABLE.exists() else {}
    return entry.get("select", "kmeans")


def default_name(key: str) -> str:
    """The results file of a shipped model's default forecasts on its test split."""
    return f"{key}_lrvq_learned" if default_select(key) == "learned" else f"{key}_lrvq_kmeans"


def learned_label(key: str) -> str:
    """How a learned-reducer row is named: the shipped default, or an option beside it."""
    return ("learned reducer (per agent; the shipped default)" if default_select(key) == "learned"
            else "learned reducer (per agent; `--select learned`, not the default)")


def summarise_runs() -> None:
    """Budget of each trained model (epochs, seconds) from its run logs -> *_training.json.

    A stage whose log is not on this machine keeps the entry already in the file (e.g. the
    stage 1 of a model whose stage 2 was retrained on it after the stage-1 run was lost)."""
    for name, (_, config) in RUNS.items():
        before = load(f"{name}_training") or {}
        # a stage-1 run restarted from (``vqvae_start``, written by hand from that run's log) stays
        out = {"config": config, **({"vqvae_start": before["vqvae_start"]} if "vqvae_start" in before else {})}
        for stage in ("vqvae", "prior"):
            log = Path(stage_folder(name, stage)) / stage / "log.jsonl"
            if not log.exists():
                if stage in before:
                    out[stage] = before[stage]
                continue
            rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
            key = "val_recon_ade" if stage == "vqvae" else "val_loss"
            vals = [(r["epoch"], r[key]) for r in rows if key in r]
            best = min(vals, key=lambda v: v[1]) if vals else (None, None)
            out[stage] = {"epochs": rows[-1]["epoch"], "train_seconds": round(sum(r["seconds"] for r in rows), 1),
                          "best_epoch": best[0], f"best_{key}": best[1]}
            if all("cpu_seconds" in r for r in rows):  # logs since the recipe study record CPU time
                out[stage]["cpu_seconds"] = round(sum(r["cpu_seconds"] for r in rows), 1)
        if len(out) > 1:
            (RES / f"{name}_training.json").write_text(json.dumps(out, indent=2) + "\n")


def coherent(r: dict) -> bool:
    """Whether a results file's joint numbers are real scene-level numbers. Files written before
    coherence was recorded (no ``extra.coherent``) are trusted only for N = K raw samples and
    the baselines: their k-means and uniform rows were reduced agent by agent."""
    extra = r.get("extra", {})
    if "coherent" in extra:
        return bool(extra["coherent"])
    select = extra.get("params", {}).get("select")
    return select == "none" or r["method"] in ("cv", "cv-sampled")


def cells(h: dict, keys=("ade", "fde"), r: dict | None = None) -> str:
    """``ADE/FDE``; ``-`` for a null value or for joint keys of a not scene-coherent file ``r``."""
    if keys[0].startswith("joint_") and r is not None and not coherent(r):
        return "-"
    if h.get(keys[0]) is None or h.get(keys[1]) is None:
        return "-"
    return f"{h[keys[0]]:.2f}/{h[keys[1]]:.2f}"


JOINT = ("joint_ade", "joint_fde")
NOT_COHERENT = ("`-` in a joint column: the K samples are not scene-coherent (per-agent k-means centroids, "
                "or a per-agent uniform draw in files scored before it was made per scene), so no sample index "
                "is one scene future and no joint number exists.")


def collisions(r: dict, h: str) -> str:
    """A scene-coherent row's collision rate at horizon ``h`` with the truth's beside it, e.g. ``4.1% (truth 0.9%)``;
    ``-`` where the file has none (not scene-coherent, or scored before the rate was recorded)."""
    c = r["horizons"][h]
    if c.get("collision_rate") is None:
        return "-"
    return f"{100 * c['collision_rate']:.1f}% (truth {100 * c['truth_collision_rate']:.1f}%)"


def collision_note(rows: list[tuple[str, dict]]) -> str:
    """How the collision column is measured (the threshold the files record)."""
    scored = [r for _, r in rows if r["extra"].get("collision_threshold") is not None]
    if not scored:
        return ""
    r = scored[0]
    unscored = any(row["extra"].get("coherent")  # a scene-coherent row without the rate at its last horizon
                   and row["horizons"][max(row["horizons"], key=float)].get("collision_rate") is None
                   for _, row in rows)
    return (f"Collisions: the share of joint forecasts (one sample index across the scene's agents) in which two agents "
            f"come closer than {r['extra']['collision_threshold']:g} {r['unit']} at the same step within the horizon, "
            f"with the ground truth's own share beside it (docs/METHOD.md#metrics); `-`: not scene-coherent"
            + (", or scored before the rate was recorded." if unscored else "."))


def method_table(rows: list[tuple[str, dict]], published: list) -> list[str]:
    horizons = sorted(rows[0][1]["horizons"], key=float)
    lines = ["| method | " + " | ".join(f"{h} s" for h in horizons) + " | joint at "
             + horizons[-1] + " s | collisions |", "|---" * (len(horizons) + 3) + "|"]
    for label, r in rows:
        hs = r["horizons"]
        lines.append(f"| {label} | " + " | ".join(cells(hs[h]) for h in horizons)
                     + f" | {cells(hs[horizons[-1]], JOINT, r)} | {collisions(r, horizons[-1])} |")
    for label, values in published:
        lines.append(f"| *published:* {label} | " + " | ".join(
            f"*{values[h][0]:.2f}/{values[h][1]:.2f}*" if h in values else "-" for h in horizons) + " | - | - |")
    return lines


def best_coherent(rows: list[tuple[str, dict]], h: str) -> tuple[str, dict] | None:
    """The scene-coherent lrvq row with the lowest joint ADE at horizon ``h``."""
    coh = [(label, r) for label, r in rows if label.startswith("lrvq") and coherent(r)
           and r["horizons"][h].get("joint_ade") is not None]
    return min(coh, key=lambda lr: lr[1]["horizons"][h]["joint_ade"]) if coh else None


def joint_verdict(rows: list[tuple[str, dict]], sampled_cv: dict | None) -> str:
    """One generated sentence per horizon: does lrvq's best coherent row beat sampled constant
    velocity on joint ADE and joint FDE (the scene-level target of the joint-metrics issue)?"""
    if sampled_cv is None:
        return ""
    parts = []
    for h in sorted(sampled_cv["horizons"], key=float):
        best = best_coherent(rows, h)
        if best is None:
            continue
        label, r = best
        ours, cv = r["horizons"][h], sampled_cv["horizons"][h]
        wins = [m for m in ("joint_ade", "joint_fde") if ours[m] < cv[m]]
        verdict = ("beats it on both" if len(wins) == 2 else "does NOT beat it on "
                   + " or ".join(m.replace("joint_", "joint ").upper().replace("JOINT", "joint")
                                 for m in ("joint_ade", "joint_fde") if m not in wins))
        parts.append(f"{h} s: {label.replace('lrvq, ', '')} {cells(ours, JOINT)} vs {cells(cv, JOINT)}, {verdict}")
    return ("Best scene-coherent lrvq row against sampled constant velocity, joint minADE/minFDE: "
            + "; ".join(parts) + ".") if parts else ""


def dataset_section(title: str, key: str, spec_name: str, note: str) -> list[str]:
    """A model scored on the first scenes of the test split only (``extra.limit``) is compared
    with baselines from the same scenes (``subset_*`` files, ``--limit``)."""
    rows = []
    first = load(f"{key}_lrvq_kmeans")
    subset = bool(first and first["extra"].get("limit"))
    base = f"subset_{spec_name}" if subset else f"baseline_{spec_name}"
    for label, name in ((f"lrvq, {learned_label(key)}", f"{key}_lrvq_learned"),
                        ("lrvq, 200 -> 20 k-means (per agent; the paper's protocol)", f"{key}_lrvq_kmeans"),
                        ("lrvq, 200 -> 20 scene k-means", f"{key}_lrvq_kmeans-scene"),
                        ("lrvq, 200 -> 20 scene medoids", f"{key}_lrvq_medoid-scene"),
                        ("lrvq, 20 uniform of 200", f"{key}_lrvq_uniform"),
                        ("lrvq, N = K = 20", f"{key}_lrvq_n20"),
                        ("constant velocity (1 sample)", f"{base}_cv"),
                        ("sampled constant velocity (K=20)", f"{base}_cv-sampled")):
        r = load(name)
        if r is not None:
            rows.append((label, r))
    if not rows or load(f"{key}_lrvq_kmeans") is None:
        return []
    main = load(f"{key}_lrvq_kmeans")
    lines = [f"## {title}", "", note, "",
             f"Test split: {main['num_agents']} agents in {main['num_scenes']} scenes"
             f"{' (the first ' + str(main['extra']['limit']) + ' scenes of the split; baselines on the same scenes)' if main['extra'].get('limit') else ''}; "
             f"minADE/minFDE (K=20) in {main['unit']}; reverse steps: {main['extra']['params']['steps']}"
             + (f"; sampling temperature {main['extra']['params']['temperature']}"
                if "temperature" in main["extra"]["params"] else "")
             + (f"; per-agent k-means time weight {main['extra']['params']['kmeans_time_weight']}"
                if "kmeans_time_weight" in main["extra"]["params"] else "")
             + f" (the shipped defaults, chosen on validation: docs/study/SAMPLER_SETTINGS.md#{key})" + ".", ""]
    lines += method_table(rows, PUBLISHED.get(key, []))
    if any(not coherent(r) for _, r in rows):
        lines += ["", NOT_COHERENT]
    if collision_note(rows):
        lines += ["", collision_note(rows)]
    horizons = sorted(main["horizons"], key=float)
    if len(horizons) > 1:  # the table above gives joint numbers at the last horizon only
        lines += ["", "Joint (scene-level) minADE/minFDE at every horizon, scene-coherent rows:", "",
                  "| method | " + " | ".join(f"{h} s" for h in horizons) + " |", "|---" * (len(horizons) + 1) + "|"]
        lines += [f"| {label} | " + " | ".join(cells(r["horizons"][h], JOINT, r) for h in horizons) + " |"
                  for label, r in rows if coherent(r)]
    learned = load(f"{key}_lrvq_learned")
    if learned is not None:  # its sampler differs from the paper-protocol draw of the other rows
        lines += ["", learned_note(key, learned) + f" The other lrvq rows are one draw with "
                  f"{sampler(main).split(', ', 1)[1]}."]
    verdict = joint_verdict(rows, dict(rows).get("sampled constant velocity (K=20)"))
    if verdict:
        lines += ["", verdict]
    rec, prior = main["extra"]["reconstruction"], main["extra"]["prior"]
    lines += ["", f"Stage 1 reconstruction on test: ADE {rec['recon_ade']:.3f} / FDE {rec['recon_fde']:.3f} {main['unit']}, "
              f"codebook perplexity {rec['perplexity']:.2f}, codewords used {rec['usage']:.0%}. Prior code accuracy: "
              f"{prior['acc_masked']:.3f} from all-[MASK] (the context alone), {prior['acc']:.3f} at random steps"
              + (f", {prior['acc_chain']:.3f} from one fully sampled reverse chain (the authors' measure)"
                 if "acc_chain" in prior else "") + ".", ""]
    t = load(f"{key}_training")
    if t:
        def spent(stage: dict) -> str:  # CPU time where the log records it (wall time is inflated by other jobs)
            cpu = f"{stage['cpu_seconds'] / 60:.1f} CPU-min, " if "cpu_seconds" in stage else ""
            return f"{cpu}{stage['train_seconds'] / 60:.1f} min of training loop"

        lines.append(f"Budget of the last run of each stage: stage 1 {t['vqvae']['epochs']} epochs "
                     f"({spent(t['vqvae'])}, best epoch {t['vqvae']['best_epoch']}), "
                     f"stage 2 {t['prior']['epochs']} epochs ({spent(t['prior'])}, best epoch "
                     f"{t['prior']['best_epoch']}); one CPU thread each, with other jobs sharing the 2 cores (so wall times are inflated).")
        lines.append("")
    limit = f" --limit {main['extra']['limit']}" if main["extra"].get("limit") else ""
    steps = main["extra"]["params"]["steps"]
    shipped = Path("src/lrvq/weights") / f"{key}.safetensors"
    ckpt = key if shipped.exists() else main["extra"]["checkpoint"]
    scene = load(f"{key}_lrvq_kmeans-scene")
    if scene is not None:  # rescored: every selection from one draw, and N = K
        scoring = (f"`python bench/rescore_all.py --datasets {key} --steps {steps}` (one draw of 200 reduced by "
                   f"`--select {','.join(scene['extra']['modes_in_draw'])}`, then `--samples 20 --select none`; "
                   f"{scene['extra']['seconds'] / 60:.0f} min for the draw)")
    else:
        scoring = (f"`lrvq evaluate --checkpoint {ckpt} --steps {steps}{limit}`"
                   + (" (add `--select uniform` for the uniform row" if load(f"{key}_lrvq_uniform") else "")
                   + (", `--samples 20 --select none` for N = K" if load(f"{key}_lrvq_n20") else "")
                   + (")" if load(f"{key}_lrvq_uniform") else ""))
    lines.append(f"Commands: training `lrvq fit --config {t['config'] if t else '...'}`; scoring {scoring}"
                 + f"; baselines `lrvq evaluate --dataset {spec_name} --method cv|cv-sampled --k 20{limit}`.")
    return lines + [""] + reducer_cost(key) + figures(key)


def learned_note(key: str, learned: dict) -> str:
    """Where a learned-reducer row's setting comes from, and the command that scores it."""
    p = learned["extra"]["params"]
    if default_select(key) == "learned":
        return (f"The learned-reducer row is the shipped default ({sampler(learned)}: the reduction, N and steps "
                f"chosen on validation, docs/study/REDUCER_STUDY.md; `lrvq evaluate --checkpoint {key}`).")
    return (f"The learned-reducer row ({sampler(learned)}) is not the default: validation kept k-means "
            f"(docs/study/REDUCER_STUDY.md); its N and steps are the cheapest learned setting within 1% of the best "
            f"learned one in the validation study below (`lrvq evaluate --checkpoint {key} --select learned "
            f"--samples {p['samples']} --steps {p['steps']}`).")


def reducer_cost(key: str) -> list[str]:
    """The validation study of reductions against cost (bench/reducer_cost.py), when it was run."""
    c = load(f"{key}_reducer_cost_val")
    if c is None:
        return []
    steps = sorted({r["steps"] for r in c["rows"]})
    ns = sorted({r["samples"] for r in c["rows"]})
    cell = {(r["select"], r["steps"], r["samples"]): r for r in c["rows"]}
    lines = [f"**Reduction against cost, validation** ({c['num_agents']} agents; minADE/minFDE and seconds per agent on "
             f"one thread; `{c['command']}`). The rule picks: {c['chosen']['select']}, N = {c['chosen']['samples']}, "
             f"{c['chosen']['steps']} steps ({c['chosen']['rule']})"
             + (f"; among the learned rows alone: N = {c['chosen_learned']['samples']}, {c['chosen_learned']['steps']} steps"
                if c.get("chosen_learned") else "")
             + (f"; the shipped default: {default_select(key)}" if default_select(key) != c["chosen"]["select"] else "")
             + ".", "",
             "| reduction | steps | " + " | ".join(f"N = {n}" for n in ns) + " |", "|---" * (len(ns) + 2) + "|"]
    for select in sorted({r["select"] for r in c["rows"]}):
        for st in steps:
            lines.append(f"| {select} | {st} | " + " | ".join(
                f"{cell[select, st, n]['ade']:.2f}/{cell[select, st, n]['fde']:.2f} ({cell[select, st, n]['seconds_per_agent']:.2f} s)"
                if (select, st, n) in cell else "-" for n in ns) + " |")
    plot = Path("docs/img") / f"{key}_reducer_cost_val.png"
    return lines + ([""] + [f"![{key}: reductions against cost on validation](img/{plot.name})"] if plot.exists() else []) + [""]


FIGURES = {  # results key -> (scene index of the test split, extra `lrvq plot` options, file name)
    "sdd": [(1029, "", "sdd_forecast_1029.png"), (1029, "--select kmeans-scene --modes", "sdd_modes_1029.png"),
            (3, "", "sdd_forecast_3.png"), (3, "--agent 2", "sdd_forecast_3_agent2.png")],
    "nfl": [(5, "", "nfl_forecast_5.png")],
    "nba-cle": [(5, "", "nba-cle_forecast_5.png")],
    "ethucy-eth": [(30, "", "ethucy-eth_forecast_30.png")],
}


def figure_command(key: str, scene: int, options: str, name: str) -> str:
    return f"lrvq plot --checkpoint {key} --scene {scene}{' ' + options if options else ''} --output docs/img/{name}"


def figures(key: str) -> list[str]:
    """The example forecasts of FIGURES that exist under docs/img, each with the command that drew it."""
    lines = []
    for scene, options, name in FIGURES.get(key, []):
        if (Path("docs/img") / name).exists():
            lines += [f"![{key} test scene {scene}{', ' + options if options else ''}](img/{name})", "",
                      f"`{figure_command(key, scene, options, name)}`", ""]
    return lines


def ethucy_sampler() -> str:
    """The reverse steps, temperature and speed cap each ETH/UCY model was scored with (its results' params):
    the most common setting, then each model's differences from it."""
    def knobs(params: dict) -> tuple[str, ...]:
        return (f"{params['steps']} reverse steps",) + ((f"temperature {params['temperature']}",) if "temperature" in params else ()) \
            + ((f"speed cap {params['speed_cap']:.4g} m per step",) if "speed_cap" in params else ())
    each = {s: knobs(r["extra"]["params"]) for s in ETHUCY if (r := load(f"ethucy-{s}_lrvq_kmeans"))}
    if not each:
        return ""
    common = max(set(each.values()), key=list(each.values()).count)
    others = [f"{s} " + ", ".join(k for k in knob if k not in common) for s, knob in each.items() if knob != common]
    return ", ".join(common) + (" (" + "; ".join(others) + ": chosen on validation, docs/study/SAMPLER_SETTINGS.md)" if others else "")


def learned_cell(r: dict | None, h: str) -> str:
    """A learned-reducer result with its N and steps, e.g. ``0.16/0.27 (N 20, 5 steps)``."""
    if r is None:
        return "-"
    p = r["extra"]["params"]
    return f"{cells(r['horizons'][h])} (N {p['samples']}, {p['steps']} steps)"


def ethucy_section() -> list[str]:
    """One row per held-out scene: each scene has its own model, scored on (the first scenes
    of) its test split, with the baselines on exactly the same scenes."""
    rows = []
    for s in ETHUCY:
        main = load(f"ethucy-{s}_lrvq_kmeans")
        if main is None:
            continue
        full = load(f"baseline_ethucy-{s}_cv")
        limit = main["extra"].get("limit") if full is None or full["num_scenes"] != main["num_scenes"] else None
        base = f"subset_ethucy-{s}" if limit else f"baseline_ethucy-{s}"
        cv, sc = load(f"{base}_cv"), load(f"{base}_cv-sampled")
        scene, uni, n20, learned = (load(f"ethucy-{s}_lrvq_{m}") for m in ("kmeans-scene", "uniform", "n20", "learned"))
        h = "4.8"

        def both(r):  # per-agent and joint cells of one results file
            return f"{cells(r['horizons'][h])} | {cells(r['horizons'][h], JOINT, r)}" if r else "- | -"

        rows.append(f"| {s} | {main['num_agents']} agents, {main['num_scenes']} scenes{' (first ' + str(limit) + ')' if limit else ' (all)'} | "
                    f"{cells(main['horizons'][h])} | {learned_cell(learned, h)} | {both(scene)} | {both(uni)} | {both(n20)} | "
                    f"{cells(cv['horizons'][h]) if cv else '-'} | {both(sc)} | "
                    f"*{MART_ETHUCY[s][0]:.2f}/{MART_ETHUCY[s][1]:.2f}* |")
    verdicts = []
    for s in ETHUCY:
        main = load(f"ethucy-{s}_lrvq_kmeans")
        full = load(f"baseline_ethucy-{s}_cv-sampled")
        if main is None or full is None or main["extra"].get("limit"):
            continue
        scored = [(label, r) for label, r in ((f"lrvq, {m}", load(f"ethucy-{s}_lrvq_{m}"))
                                              for m in ("kmeans-scene", "medoid-scene", "uniform", "n20")) if r]
        v = joint_verdict(scored, full)
        if v:
            verdicts.append(f"{s}: " + v.split(": ", 1)[1])
    if not rows:
        return []
    partial = any("(first " in r for r in rows)
    scored = ("Test scenes are time windows in file order; on the larger test splits only the first scenes "
              "are scored (column 2), and the baselines are computed on the same scenes." if partial else
              "Every scene is scored on its whole test split.")
    lines = ["## ETH/UCY (leave one scene out, metres; not in the paper)", "",
             "One model per held-out scene, trained on the other scenes (Social-GAN split, windows with at "
             f"least 2 pedestrians). {scored} minADE/minFDE at 4.8 s, K = 20, {ethucy_sampler()}.", "",
             "| held-out scene | scored | lrvq 200 -> 20 k-means (per agent) | lrvq learned reducer (per agent) "
             "| lrvq scene k-means | joint "
             "| lrvq 20 uniform of 200 | joint | lrvq N = K = 20 | joint "
             "| CV (1 sample) | sampled CV (K=20) | joint | *published: MART (full test)* |",
             "|---" * 14 + "|", *rows, "",
             "Joint columns belong to the column on their left. The learned reducer is not these models' default "
             "(docs/study/REDUCER_STUDY.md: ETH/UCY's provided validation split shares recordings with training, so it "
             "cannot choose a trained reducer); its N and steps (in the cell) are the cheapest learned setting within 1% "
             "of the best learned one on validation (`lrvq evaluate --checkpoint ethucy-<scene> --select learned "
             "--samples N --steps S`). " + NOT_COHERENT
             + (" Scenes without a scene k-means entry were scored before it existed." if partial else ""), ""]
    if verdicts:
        lines += ["Best scene-coherent lrvq row against sampled constant velocity, joint minADE/minFDE at 4.8 s "
                  "(n20 = N = K = 20): " + " ".join(verdicts), ""]
    rates, scored = [], []
    for s in ETHUCY:
        each = [(m, r) for m in ("kmeans-scene", "learned-scene", "n20")
                if (r := load(f"ethucy-{s}_lrvq_{m}")) and collisions(r, "4.8") != "-"]
        scored += [r for _, r in each]
        if each:
            rates.append(f"{s}: " + ", ".join(f"{m} joint {cells(r['horizons']['4.8'], JOINT, r)}, collisions "
                                              f"{collisions(r, '4.8')}" for m, r in each))
    if rates:
        lines += [collision_note([("", r) for r in scored]) + " At 4.8 s (learned-scene: the reducer's joint head, "
                  "eth's file only, 200 guesses at 10 steps; not a default): " + "; ".join(rates) + ".", ""]
    budgets = []
    for s in ETHUCY:
        t = load(f"ethucy-{s}_training")
        if t and "prior" in t:
            parts = [t[k] for k in ("vqvae_start", "vqvae", "prior") if k in t]  # vqvae_start: before a restart
            epochs = " + ".join(str(p["epochs"]) for p in parts)
            minutes = " + ".join(f"{p['train_seconds'] / 60:.1f}" for p in parts)
            budgets.append(f"{s} {epochs} epochs ({minutes} min)")
    if budgets:
        lines += ["Budgets (training loop, one CPU thread, other jobs sharing the cores): " + "; ".join(budgets) + ".", ""]
    def command(s: str) -> str:
        folder, config = RUNS[f"ethucy-{s}"]
        if isinstance(folder, dict):  # the stages come from two runs: fit reruns both, logs in docs/logs
            logs = ", ".join(dict.fromkeys(f if Path(f).is_dir() else f"{f} for {stage}, lost with an earlier machine"
                                           for stage, f in folder.items()))  # one folder may hold both stages
            return f"{s}: `lrvq fit --config {config}` (logs: {logs})"
        return f"{s}: `lrvq fit --config {config} train.out_dir={folder}`"

    training = "; ".join(command(s) for s in ETHUCY)
    lines += [f"Commands: training {training}; shipping `lrvq export runs/ethucy-<scene>-cpu/prior "
              "src/lrvq/weights/ethucy-<scene>.safetensors` (float16 weights; the numbers above are from the shipped "
              "file); scoring on the whole split, every 200 -> 20 selection from one draw, then N = K and the "
              "baselines: `python bench/rescore_all.py --datasets ethucy-<scene>` (the same as `lrvq evaluate "
              "--checkpoint ethucy-<scene> --select kmeans,kmeans-scene,medoid-scene,uniform`, `--samples 20 "
              "--select none`, and `lrvq evaluate --dataset ethucy:<scene> --method cv|cv-sampled --k 20`)."
              + (" Rows scored on their first scenes used `--limit L`." if partial else ""), ""]
    for s in ETHUCY:
        lines += figures(f"ethucy-{s}")
    return lines


# The accuracy issue's targets on the whole test splits (per-agent 200 -> 20, the shipped models):
# (results key, horizon, what, at most ADE20, at most FDE20); reconstruction targets separately.
FORECAST_TARGETS = (("sdd", "4.8", "SDD ADE20/FDE20 at 4.8 s (px)", 7.86, 12.68),
                    ("nfl", "3.2", "NFL ADE20/FDE20 at 3.2 s (m)", 1.10, 1.90),
                    ("nba-cle", "4.0", "nba-cle ADE20/FDE20 at 4 s (m)", 0.95, 1.25))
RECON_TARGETS = (("sdd", "SDD stage-1 reconstruction ADE (px)", 3.5), ("nfl", "NFL stage-1 reconstruction ADE (m)", 0.30))
ETHUCY_TARGET = (0.25, 0.45)  # five-scene average; and every scene >= 10% below sampled CV on both
SDD_BUDGET_MIN = 180.0  # both stages in at most 3 CPU-hours
# CPU-min of the shipped SDD chain's stages whose logs are not in docs/logs (the first, 300-epoch
# stage 1, runs/sdd-video-scale: its log was lost with an older machine; quoted from it when shipped)
SDD_CHAIN_LOST = {"the first stage 1, 300 epochs of runs/sdd-video-scale": 48.4}
SDD_CHAIN_LOGS = ("docs/logs/sdd-c200-lr1e3/vqvae", "docs/logs/sdd-c400-lr1e3/vqvae",
                  "docs/logs/sdd-c600-lr1e3/vqvae", "docs/logs/sdd-c600-aux1-p300/prior")


def _status(value: float, target: float, unit: str) -> str:
    return "met" if value <= target else f"**missed by {value - target:.2f} {unit}** ({(value / target - 1):.1%})"


def _pair_status(a: float, f: float, ta: float, tf: float, unit: str, prefix: str = "") -> str:
    """``met`` when ADE20 and FDE20 are both at most their targets, else what is missed and by how much."""
    if a <= ta and f <= tf:
        return "met"
    return "; ".join(f"{prefix}{n} {_status(v, t, unit)}" for n, v, t in (("ADE20", a, ta), ("FDE20", f, tf)) if v > t)


def log_cpu_minutes(folder: str) -> float | None:
    """CPU-minutes of one training stage from its log (None if the log or its CPU times are missing)."""
    log = Path(folder) / "log.jsonl"
    if not log.exists():
        return None
    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    if not rows or not all("cpu_seconds" in r for r in rows):
        return None
    return sum(r["cpu_seconds"] for r in rows) / 60


def targets_section() -> list[str]:
    """Where each target of the accuracy issue stands, from the results files of the shipped models."""
    lines = ["## Targets of the accuracy issue, where they stand", "",
             "Whole test splits, the shipped models, per-agent 200 -> 20 k-means (docs/RESULTS.md has each dataset's full "
             "table and commands; docs/study/RESULTS.md, \"Where we are behind, and why\", says what was tried).", "",
             "| target | at most | shipped | status |", "|---|---|---|---|"]
    for key, name, target in RECON_TARGETS:
        r = load(f"{key}_lrvq_kmeans")
        if r is not None:
            v = r["extra"]["reconstruction"]["recon_ade"]
            lines.append(f"| {name} | {target:.2f} | {v:.2f} | {_status(v, target, r['unit'])} |")
    for key, h, name, ta, tf in FORECAST_TARGETS:
        r = load(f"{key}_lrvq_kmeans")
        if r is None or h not in r["horizons"]:
            continue
        a, f = r["horizons"][h]["ade"], r["horizons"][h]["fde"]
        lines.append(f"| {name} | {ta:.2f}/{tf:.2f} | {a:.2f}/{f:.2f} | {_pair_status(a, f, ta, tf, r['unit'])} |")
    scenes = []
    for s in ETHUCY:
        r, sc = load(f"ethucy-{s}_lrvq_kmeans"), load(f"baseline_ethucy-{s}_cv-sampled")
        if r is None or sc is None or sc["num_agents"] != r["num_agents"]:
            break
        m, b = r["horizons"]["4.8"], sc["horizons"]["4.8"]
        scenes.append((s, m["ade"], m["fde"], 1 - m["ade"] / b["ade"], 1 - m["fde"] / b["fde"]))
    if len(scenes) == len(ETHUCY):
        a = sum(x[1] for x in scenes) / len(scenes)
        f = sum(x[2] for x in scenes) / len(scenes)
        ta, tf = ETHUCY_TARGET
        both = "met" if a <= ta and f <= tf else f"missed (ADE20 {_status(a, ta, 'm')}, FDE20 {_status(f, tf, 'm')})"
        lines.append(f"| ETH/UCY five-scene average ADE20/FDE20 at 4.8 s (m) | {ta:.2f}/{tf:.2f} | {a:.3f}/{f:.3f} | {both} |")
        worst = min(scenes, key=lambda x: min(x[3], x[4]))
        margin = min(worst[3], worst[4])
        lines.append(f"| ETH/UCY every scene below sampled CV on ADE20 and FDE20 | -10% | worst: {worst[0]} "
                     f"{-worst[3]:+.1%}/{-worst[4]:+.1%} | {'met' if margin >= 0.10 else f'**missed** ({worst[0]})'} |")
    chain = [(folder, log_cpu_minutes(folder)) for folder in SDD_CHAIN_LOGS]
    if all(m is not None for _, m in chain):
        total = sum(SDD_CHAIN_LOST.values()) + sum(m for _, m in chain)
        parts = " + ".join([f"{m:.1f}" for m in SDD_CHAIN_LOST.values()] + [f"{m:.1f}" for _, m in chain])
        lines.append(f"| SDD training, both stages (CPU-min) | {SDD_BUDGET_MIN:.0f} | {total:.1f} | "
                     f"{'met' if total <= SDD_BUDGET_MIN else '**over**'} |")
        lines += ["", f"SDD's chain: {parts} CPU-min: {'; '.join(SDD_CHAIN_LOST)} (its log was lost with an older "
                  f"machine: the figure quoted when it shipped), then the CPU time that the logs of "
                  f"{', '.join(f for f, _ in chain)} record (summed unrounded)."]
    if any(line.startswith("| SDD") and "missed" in line for line in lines):
        lines += ["", SDD_MISSED]
    return lines + [""]


SDD_MISSED = (
    "**What was tried where a target is missed (SDD), and the next lever.** First the stage-1 recipe study on "
    "validation (below: validation reconstruction against CPU-minutes, the same model size; table and commands in "
    "docs/study/RECIPE_STUDY.md), then one rule after another, each written before its numbers and judged on held-out "
    "training videos: longer stage 1s and restarts at the peak learning rate, scale augmentation, priors on rotated "
    "scenes, longer and 2-layer priors, a heavier x0 loss, the constant-velocity residual frame, sampling temperature, "
    "reverse steps, the k-means time weight and classifier-free guidance (\"Where we are behind, and "
    "why\" at the end of docs/study/RESULTS.md; docs/study/RECIPE_STUDY.md, \"What next\", lists which won). Next levers, none tried: a "
    "stage 1 trained with a term for the prior's loss (each sharper stage 1 so far was harder for its prior), a "
    "smaller codebook with the longer stage 1, and selection on several held-out-video folds (one pair of videos "
    "decides a 1.4% margin today).\n\n![recipe study: validation reconstruction against CPU-minutes](img/recipe_study_sdd.png)")


# ----------------------------------------------------------------------------- README.md

# The README's one results table: the shipped models on their whole test splits, with the
# defaults a user gets (default_name: the learned reducer's file where validation chose it, else
# k-means), beside the paper's protocol (k-means) and the learned reducer. One row per entry:
# (dataset label, results key in docs/results, horizon in s, key of PAPER / BEST_PUBLISHED, or
# None). To add a row, add an entry here, write its results files with the commands that make
# them, and rerun `python bench/write_results.py`.
README_ROWS = [
    ("SDD (px, 4.8 s)", "sdd", "4.8", "sdd"),
    ("NFL (m, 3.2 s)", "nfl", "3.2", "nfl"),
    ("nba-cle, 14 games: **not** LED's NBA benchmark (m, 4 s)", "nba-cle", "4.0", None),
    ("ETH/UCY eth (m, 4.8 s)", "ethucy-eth", "4.8", "ethucy-eth"),
    ("ETH/UCY hotel (m, 4.8 s)", "ethucy-hotel", "4.8", "ethucy-hotel"),
    ("ETH/UCY univ (m, 4.8 s)", "ethucy-univ", "4.8", "ethucy-univ"),
    ("ETH/UCY zara1 (m, 4.8 s)", "ethucy-zara1", "4.8", "ethucy-zara1"),
    ("ETH/UCY zara2 (m, 4.8 s)", "ethucy-zara2", "4.8", "ethucy-zara2"),
]
# Published ADE20/FDE20 (per agent, best of 20), from ../shared/ANCHORS.md. PAPER: the LRVQ paper
# (it reports no ETH/UCY; its NFL row is the 2017 season only, ours mixes 2017 with 2018-19 plays).
PAPER = {"sdd": (7.86, 12.68), "nfl": (0.98, 1.68)}
# The best published per-agent row on the same benchmark (lowest ADE20; SDD's DDTA row, unverified, left out).
BEST_PUBLISHED = {
    "sdd": ("PPT", 7.03, 10.65), "nfl": ("LRVQ", 0.98, 1.68),
    "ethucy-eth": ("NMRF", 0.25, 0.37), "ethucy-hotel": ("NMRF", 0.11, 0.17), "ethucy-univ": ("MART", 0.25, 0.45),
    "ethucy-zara1": ("MART", 0.17, 0.29), "ethucy-zara2": ("MART", 0.13, 0.22),
}
TIMES = RES / "readme_times.json"  # bench/time_readme_commands.py; {"placeholder": true} until measured


def sampler(r: dict) -> str:
    """The sampler settings a results file was scored with, e.g. ``200 -> 20 kmeans, 20 steps, T 0.8``."""
    p = r["extra"]["params"]
    parts = [f"{p['samples']} -> {r['k']} {p['select']}" if p["select"] != "none" else f"N = K = {r['k']}",
             f"{p['steps']} steps"]
    parts += [f"T {p['temperature']:g}"] if "temperature" in p else []
    parts += [f"W {p['kmeans_time_weight']:g}"] if "kmeans_time_weight" in p else []
    parts += [f"cap {p['speed_cap']:.3g}"] if "speed_cap" in p else []
    parts += [f"g {p['guidance']:g}"] if "guidance" in p else []
    return ", ".join(parts)


def readme_table() -> list[str]:
    """The README's results table (README_ROWS): a row whose results file is missing is left out."""
    lines = ["| dataset (unit, horizon) | test agents | **lrvq**, shipped default | its sampler | lrvq, k-means "
             "(the paper's protocol) | lrvq, learned reducer | sampled CV | LRVQ paper | best published |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, key, h, published in README_ROWS:
        name = default_name(key)
        r = load(name)
        if r is None:
            continue
        for other in (r, load(f"{key}_lrvq_kmeans"), load(f"{key}_lrvq_learned")):
            if other is not None and other["extra"].get("limit"):
                raise ValueError(f"{key}: scored on the first {other['extra']['limit']} scenes only; "
                                 "the README shows whole test splits")
        km, learned = load(f"{key}_lrvq_kmeans"), load(f"{key}_lrvq_learned")
        cv = load("baseline_" + r["dataset"].replace(":", "-") + "_cv-sampled") or load(f"baseline_{key}_cv-sampled")
        paper = PAPER.get(published or "")
        best = BEST_PUBLISHED.get(published or "")
        lines.append(f"| {label} | {r['num_agents']:,} | **{cells(r['horizons'][h]).replace('/', ' / ')}** | {sampler(r)} | "
                     f"{cells(km['horizons'][h]).replace('/', ' / ') if km else '-'} | "
                     f"{learned_cell(learned, h).replace('/', ' / ') if learned else '-'} | "
                     f"{cells(cv['horizons'][h]).replace('/', ' / ') if cv else '-'} | "
                     f"{f'*{paper[0]:.2f} / {paper[1]:.2f}*' if paper else '-'} | "
                     f"{f'*{best[1]:.2f} / {best[2]:.2f}* ({best[0]})' if best else '-'} |")
    return lines


def readme_times() -> list[str]:
    """The measured times of the README's two commands (bench/time_readme_commands.py), or the marked placeholder."""
    t = json.loads(TIMES.read_text()) if TIMES.exists() else {"placeholder": True}
    if t.get("placeholder") or not t.get("commands"):
        return ["**Times: placeholder, not measured yet.** `python bench/time_readme_commands.py` runs both "
                "commands from a fresh clone 3 times each and writes `docs/results/readme_times.json`."]
    parts = []
    for name, what in (("main", "main job"), ("tests", "tests")):
        c = t["commands"].get(name)
        if c:
            parts.append(f"{what} {c['median_s'] / 60:.1f} min (median; {c['min_s'] / 60:.1f}-{c['max_s'] / 60:.1f})")
    fresh = ", no data folder and empty caches" if "no data folder anywhere" in t.get("how", "") else ""
    return [f"Measured from a fresh clone, install included{fresh}, {t['repeats']} runs each: " + ", ".join(parts)
            + f"; {t['cpu']}, {t['cores']} cores, {t['measured']} (`python bench/time_readme_commands.py`)."]


def replace_between(text: str, name: str, lines: list[str]) -> str:
    """``text`` with the lines between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` replaced."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text or end not in text:
        raise ValueError(f"README.md has no {start} ... {end} markers")
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1]
    return head + start + "\n" + "\n".join(lines) + "\n" + end + tail


def write_readme(path: Path = Path("README.md")) -> None:
    text = path.read_text()
    text = replace_between(text, "results-table", readme_table())
    text = replace_between(text, "times", readme_times())
    path.write_text(text)


# ----------------------------------------------------------------------------- docs/BENCHMARKS.md

def benchmarks_page() -> list[str]:
    """Current speed figures, each with its command and CPU, from bench/results/*.json and the
    evaluations' own timings (``extra.seconds``)."""
    lines = ["# Benchmarks", "",
             "Speed of training and forecasting on CPUs. This page is generated by `python bench/write_results.py` "
             "from the JSON files named in each section, each written by the command beside it; every figure names "
             "the machine its file records (the CPU model where it was recorded). How the sampler's defaults were chosen, and the history of its speed-ups: "
             "docs/study/BENCHMARKS.md.", ""]
    lines += ["## The README's commands", "", *readme_times(), ""]
    lines += ["## Evaluating a shipped model on its whole test split", "",
              "Wall time of the forecasting pass (the shipped defaults, and the paper's protocol of 200 guesses per agent "
              "reduced to K = 20 by k-means where they differ: the sampler column; the "
              "reconstruction and prior-accuracy reports add about a minute), from the results file's `extra.seconds`. "
              "Command: `lrvq evaluate --checkpoint NAME --threads T --output docs/results/NAME_lrvq_kmeans.json` "
              "(bench/rescore_all.py runs it for every model; files scored with several selections of one draw "
              "give the draw's time).", "",
              "| model | test agents | sampler | threads | CPU | seconds | ms per agent |", "|---|---|---|---|---|---|---|"]
    for name in (n for _, key, _, _ in README_ROWS for n in dict.fromkeys((default_name(key), f"{key}_lrvq_kmeans"))):
        r = load(name)
        if r is None or "seconds" not in r["extra"]:
            continue
        m = r["extra"].get("machine", {})
        lines.append(f"| {name.split('_lrvq')[0]} | {r['num_agents']:,} | {sampler(r)} | {m.get('threads', '?')} | "
                     f"{m.get('cpu', '?')} | {r['extra']['seconds']:.0f} | {1000 * r['extra']['seconds'] / r['num_agents']:.0f} |")
    lines.append("")
    inf = Path("bench/results/inference.json")
    if inf.exists():
        d = json.loads(inf.read_text())
        cur = d.get("current_model")
        lines += ["## Forecasting speed per agent (`bench/inference.py` -> `bench/results/inference.json`)", "",
                  f"Measured {d['date']} on {d['machine']}, median of {d['repeats']} runs; load average (1 min) "
                  f"{d['load_average_1min']['median']:.1f}. Command: `python bench/inference.py`.", "",
                  "| N -> K | reverse steps | scenes (agents) | seconds per agent | against the original code |",
                  "|---|---|---|---|---|"]
        if cur:
            lines.append(f"| {cur['samples']} -> 20 {cur['select']} (shipped `{cur['checkpoint']}`) | {cur['steps']} | "
                         f"{cur['scenes']} ({cur['agents']}) | {cur['new_s_per_agent']:.3f} | - |")
        for r in d["runs"]:  # the sampler on the sdd weights of d["baseline_commit"], same architecture
            if r["select"] == "none" or "speedup_vs_original" in r:
                vs = f"{r['speedup_vs_original']:.1f}x faster" if "speedup_vs_original" in r else "-"
                lines.append(f"| {r['samples']} -> 20 {r['select']} (sdd of commit {d['baseline_commit']}) | {r['steps']} | "
                             f"{r['scenes']} ({r['agents']}) | {r['new_s_per_agent']:.3f} | {vs} |")
        lines += ["", "The original code (aimagelab/LRVQ) was measured on the same machine at its 100 reverse steps. "
                  "Seconds per agent grow about linearly with the reverse steps (the shipped sdd samples with 20).", ""]
    tt = Path("bench/results/train_throughput.json")
    if tt.exists():
        d = json.loads(tt.read_text())
        lines += ["## Stage-1 training throughput (`bench/train_throughput.py` -> `bench/results/train_throughput.json`)", "",
                  f"Forward, backward and AdamW step over whole epochs of real batches, median of 3 epochs after a warm-up; "
                  f"{d['machine']}, measured {d['date']}. Command: `python bench/train_throughput.py --threads 2 --epochs 3`.", "",
                  "| setting | epoch (s) | scenes/s | agent-trajectories/s | against the original code |", "|---|---|---|---|---|"]
        for name, r in d["settings"].items():
            vs = (f"{r['ratio_to_original']:.1f}x ({r['original_agents_per_s']:.0f}/s)" if "ratio_to_original" in r else "-")
            lines.append(f"| {name} ({r['scenes']:,} scenes, {r['agents']:,} agents) | {r['epoch_seconds_median']:.2f} | "
                         f"{r['scenes_per_s']:,.0f} | {r['agents_per_s']:,.0f} | {vs} |")
        lines.append("")
    lines += torch_versions_section() + embedded_read_section()
    budgets = []
    for _, key, _, _ in README_ROWS:
        t = load(f"{key}_training")
        if t and "vqvae" in t and "prior" in t:
            cpu = [t[k].get("cpu_seconds") for k in ("vqvae", "prior")]
            budgets.append(f"| {key} | {t['vqvae']['epochs']} | {t['vqvae']['train_seconds'] / 60:.1f} | "
                           f"{t['prior']['epochs']} | {t['prior']['train_seconds'] / 60:.1f} | "
                           f"{' + '.join(f'{c / 60:.1f}' for c in cpu if c) or '-'} |")
    if budgets:
        lines += ["## Training budgets of the shipped models (`docs/results/*_training.json`)", "",
                  "The last training run of each stage (a shipped stage 1 restarted from earlier weights counts its last run "
                  "only; docs/RESULTS.md gives each model's whole chain of commands). Minutes of the training loop, one CPU "
                  "thread, other jobs sharing the cores; CPU-minutes where the log records them. Written by "
                  "`python bench/write_results.py --summarise-runs` from the run logs in docs/logs/.", "",
                  "| model | stage-1 epochs | stage-1 min | stage-2 epochs | stage-2 min | CPU-min (stage 1 + 2) |",
                  "|---|---|---|---|---|---|", *budgets, ""]
    return lines


def torch_versions_section() -> list[str]:
    """The test suite and SDD --limit 200 on each torch version tested (bench/torch_versions.py)."""
    path = Path("bench/results/torch_versions.json")
    if not path.exists():
        return []
    d = json.loads(path.read_text())
    lines = ["## torch versions (`bench/torch_versions.py` -> `bench/results/torch_versions.json`)", "",
             f"pyproject.toml asks for `torch>=2.13`: the lowest and the newest release that installs here were "
             f"tested, at commit {d['commit']} ({d['measured']}). Per-agent minADE / minFDE (px, 4.8 s) of "
             f"`{d['command']}`, one run per seed, with the model's shipped defaults:", "",
             "| torch | test suite | " + " | ".join(f"seed {e['seed']}" for e in d["versions"][0]["evaluations"])
             + " | seed spread (std, ADE / FDE) |",
             "|---|---|" + "---|" * len(d["versions"][0]["evaluations"]) + "---|"]
    for v in d["versions"]:
        tests = v.get("tests", {}).get("summary", "-")
        cells = " | ".join(f"{e['ade']:.4f} / {e['fde']:.4f}" for e in v["evaluations"])
        lines.append(f"| {v['torch']} | {tests} | {cells} | {v['ade_seed_spread']['std']:.3f} / "
                     f"{v['fde_seed_spread']['std']:.3f} |")
    if d.get("external_data_found") is False:
        lines += ["", "The suites ran in a checkout with no data folder anywhere above it, as on a new machine: "
                      "the skipped tests are the ones that need NFL or nba-cle, which lrvq does not ship."]
    same = all(d["identical_across_versions"].values())
    lines += ["", ("Every seed gives bit-identical numbers on every version: the versions differ by nothing, "
                   "far less than the seed spread." if same else
                   "Some seeds differ across versions: compare the differences with the seed spread above."), ""]
    return lines


def embedded_read_section() -> list[str]:
    """First read of an embedded dataset, straight from xz against unpacked (bench/embedded_read.py)."""
    path = Path("bench/results/embedded_read.json")
    if not path.exists():
        return []
    d = json.loads(path.read_text())
    lines = ["## Reading the embedded datasets (`bench/embedded_read.py` -> `bench/results/embedded_read.json`)", "",
             f"A split's first read in a new process with an empty cache ({d['cpu']}; median of "
             f"{d['rows'][0]['runs']} runs; seconds from the first import of lrvq.data to the windows): straight "
             f"from the package's xz files, checksum included (what lrvq does), against unpacking the dataset to "
             f"plain files first and reading those.", "",
             "| split | straight from xz (s) | unpacked first (s) |", "|---|---|---|"]
    for r in d["rows"]:
        lines.append(f"| {r['dataset']} {r['split']} | {r['straight_median_s']:.2f} | {r['unpacked_median_s']:.2f} |")
    return lines + [""]


# ----------------------------------------------------------------------------- docs/RESULTS.md

RESULTS_INTRO = """# Results

The shipped models (`--checkpoint NAME`) on the **whole test split** of each dataset, sampled with their
shipped defaults. This page is generated by `python bench/write_results.py` from the results files in
`docs/results/`, each written by the command given under its table. Published numbers, from
`../shared/ANCHORS.md`, are in *italics* and marked *published*; they were measured with other budgets
(thousands of GPU epochs) and, for NFL and NBA, on other data. How the models and their settings were
chosen: [docs/study/](study/README.md). What the metrics mean: [docs/METHOD.md](METHOD.md#metrics).

**Protocol.** Models are selected on a validation split carved from the training data (never on test).
Forecasts: N = 200 guesses per agent from the diffusion prior, reduced to K = 20 (per-agent k-means, the
paper's protocol, unless the row says otherwise). `ADE/FDE` cells are per-agent minADE/minFDE (each agent's
best of K, ADE and FDE minima taken independently), averaged over all agents of the split; the `joint`
column takes, per scene, the one sample index that minimises the scene's mean error, and exists only for
scene-coherent selections. Each results file records its machine under `extra.machine`.
"""


# The reducer each shipped model carries: its training run's log in docs/logs/<run>/reducer/
REDUCER_RUNS = {"sdd": "sdd-reducer-attend-e150", "nfl": "nfl-reducer-attend", "nba-cle": "nba-cle-reducer-attend",
                **{f"ethucy-{s}": f"ethucy-{s}-reducer-attend" for s in ETHUCY}}


def _pct(a: float, b: float) -> str:
    """``a`` against ``b`` as a signed percentage, e.g. ``-6.1%``."""
    return f"{100 * (a / b - 1):+.1f}%"


def reducer_summary() -> list[str]:
    """One row per shipped model: its reducer's validation against k-means of the same guesses (best epoch of
    its training log), what the validation cost study picks, the learned and k-means rows on test, the default."""
    rows = []
    for key, run in REDUCER_RUNS.items():
        log = Path("docs/logs") / run / "reducer" / "log.jsonl"
        if not log.exists():
            continue
        scored = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        best = min((r for r in scored if "val_score" in r), key=lambda r: r["val_score"])
        c, learned, km = load(f"{key}_reducer_cost_val"), load(f"{key}_lrvq_learned"), load(f"{key}_lrvq_kmeans")
        h = max(km["horizons"], key=float) if km else None
        val = (f"{_pct(best['val_ade'], best['val_kmeans_ade'])} / {_pct(best['val_fde'], best['val_kmeans_fde'])} "
               f"(epoch {best['epoch']} of {len(scored)})")
        pick = (f"{c['chosen']['select']}, N {c['chosen']['samples']}, {c['chosen']['steps']} steps" if c else "-")
        test_l = learned_cell(learned, h) if learned and h else "-"
        test_k = cells(km["horizons"][h]) if km else "-"
        gap = (f"{_pct(learned['horizons'][h]['ade'], km['horizons'][h]['ade'])} / "
               f"{_pct(learned['horizons'][h]['fde'], km['horizons'][h]['fde'])}" if learned and km else "-")
        rows.append(f"| {key} | `{run}` | {val} | {pick} | {test_l} | {test_k} | {gap} | {default_select(key)} |")
    if not rows:
        return []
    return ["## The learned reducer on every shipped model", "",
            "Each shipped file carries a trained reducer (stage 3, design attend; docs/study/REDUCER_STUDY.md). "
            "Validation: the best epoch of its training run (log in docs/logs/<run>/reducer/), per-agent minADE / "
            "minFDE against k-means of the same cached validation guesses. The cost study: `bench/reducer_cost.py` on "
            "the first validation scenes, a fresh draw (its section below each dataset). Test: the whole split at the "
            "last horizon; the learned row at the cheapest learned setting within 1% of the best learned one; k-means "
            "is the paper's protocol. The default follows the rule of docs/study/REDUCER_STUDY.md: the cost study's "
            "pick, except on ETH/UCY, whose provided validation split shares recordings with training and so cannot "
            "choose a trained reducer (there k-means stays the default until a leave-one-location-out study).", "",
            "| model | reducer run | validation: learned vs k-means | cost study picks | test: learned | "
            "test: k-means | learned vs k-means on test | default |", "|---" * 8 + "|", *rows, ""]


def results_page() -> list[str]:
    out = [RESULTS_INTRO]
    out += reducer_summary()
    out += dataset_section("SDD (TrajNet split, pixels)", "sdd", "sdd", "The shipped model `--checkpoint sdd`.")
    out += dataset_section("NFL (metres)", "nfl", "nfl",
                           "Our NFL data mixes 2017 with 2018-19 plays (see the data README); the paper's row uses "
                           "the 2017 season only, so the published numbers are a rough reference.")
    out += dataset_section("NBA, small Cleveland set `nba-cle` (metres)", "nba-cle", "nba-cle",
                           "**Not LED's benchmark**: 14 games of one team; these numbers are NOT comparable with "
                           "published NBA tables (LRVQ 0.89/1.27 at 4 s on LED's data).")
    out += ethucy_section()
    base = ["## Baselines on every dataset (test split, per-agent / joint at the last horizon)", "",
            "| dataset | unit | CV | sampled CV (K=20) | sampled CV joint |", "|---|---|---|---|---|"]
    for f in sorted(RES.glob("baseline_*_cv.json")):
        cv = json.loads(f.read_text())
        sc = load(f.stem + "-sampled")
        h = max(cv["horizons"], key=float)
        base.append(f"| {cv['dataset']} | {cv['unit']} | {cells(cv['horizons'][h])} | "
                    f"{cells(sc['horizons'][h]) if sc else '-'} | {cells(sc['horizons'][h], JOINT, sc) if sc else '-'} |")
    out += base + ["", "Command: `lrvq evaluate --dataset D --method cv` and `--method cv-sampled --k 20` "
                   "(noise scales fitted on the fit split).", ""]
    for md in sorted(Path("docs").glob("ablation_*.md")):
        out += [f"## Ablation: {md.stem.replace('ablation_', '').replace('_', ' ')}", "",
                "The paper's Tables 1 and 2 rerun at the `-fast` configs' budgets (minutes per stage); written by "
                "`python bench/ablation.py`.", "", md.read_text(), ""]
    return out


# The reducer issue's targets (issue 45): the shipped default on whole test splits, per agent, and scene-level
REDUCER_TARGETS = (("sdd", "4.8", "SDD ADE20/FDE20 at 4.8 s (px), shipped default", 7.40, 11.80),
                   ("nfl", "3.2", "NFL ADE20/FDE20 at 3.2 s (m), shipped default", 0.88, 1.55),
                   ("nba-cle", "4.0", "nba-cle ADE20/FDE20 at 4 s (m), shipped default", 0.85, 1.12))
ETHUCY_REDUCER_TARGET = (0.22, 0.38)  # five-scene average of the shipped defaults
REDUCER_JOINT_TARGET = ("sdd", "4.8", "SDD joint ADE20/FDE20 at 4.8 s (px), best scene-coherent row", 9.0, 16.0)


def reducer_targets_section() -> list[str]:
    """Where each target of the reducer issue stands: the shipped default (the learned reducer where validation
    chose it, else k-means) on the whole test split."""
    lines = ["## Targets of the reducer issue, where they stand", "",
             "Whole test splits; the shipped default reduction (`<key>_lrvq_learned` where validation chose the learned "
             "reducer, else k-means; docs/study/REDUCER_STUDY.md).", "",
             "| target | at most | shipped | status |", "|---|---|---|---|"]
    for key, h, name, ta, tf in REDUCER_TARGETS:
        r = load(default_name(key))
        if r is None or h not in r["horizons"]:
            continue
        a, f = r["horizons"][h]["ade"], r["horizons"][h]["fde"]
        lines.append(f"| {name} ({r['extra']['params']['select']}) | {ta:.2f}/{tf:.2f} | {a:.2f}/{f:.2f} | "
                     f"{_pair_status(a, f, ta, tf, r['unit'])} |")
    for what, names in (("shipped defaults", [default_name(f"ethucy-{s}") for s in ETHUCY]),
                        ("learned reducer, not the default", [f"ethucy-{s}_lrvq_learned" for s in ETHUCY])):
        each = [load(n) for n in names]
        if not all(r is not None and "4.8" in r["horizons"] for r in each):
            continue
        if what.startswith("learned") and all(default_select(f"ethucy-{s}") == "learned" for s in ETHUCY):
            continue  # the defaults' row is this one
        a = sum(r["horizons"]["4.8"]["ade"] for r in each) / len(each)
        f = sum(r["horizons"]["4.8"]["fde"] for r in each) / len(each)
        ta, tf = ETHUCY_REDUCER_TARGET
        selects = sorted({r["extra"]["params"]["select"] for r in each})
        lines.append(f"| ETH/UCY five-scene average ADE20/FDE20 at 4.8 s (m), {what} ({', '.join(selects)}) | "
                     f"{ta:.2f}/{tf:.2f} | {a:.2f}/{f:.2f} | {_pair_status(a, f, ta, tf, 'm')} |")
    key, h, name, ta, tf = REDUCER_JOINT_TARGET
    coh = [r for r in (load(f"{key}_lrvq_{m}") for m in ("learned-scene", "kmeans-scene", "medoid-scene", "uniform"))
           if r is not None and r["horizons"][h].get("joint_ade") is not None]
    if coh:
        r = min(coh, key=lambda r: r["horizons"][h]["joint_ade"])
        a, f = r["horizons"][h]["joint_ade"], r["horizons"][h]["joint_fde"]
        lines.append(f"| {name} ({r['extra']['params']['select']}) | {ta:.2f}/{tf:.2f} | {a:.2f}/{f:.2f} | "
                     f"{_pair_status(a, f, ta, tf, r['unit'], 'joint ')} |")
    for key, label in (("sdd", "SDD"), ("nba-cle", "nba-cle")):  # the models whose default changed (both were 20 steps)
        c = load(f"{key}_reducer_cost_val")
        if c is None or default_select(key) != c["chosen"]["select"]:
            continue
        old = next((r for r in c["rows"] if (r["select"], r["samples"], r["steps"]) == ("kmeans", 200, 20)), None)
        if old is not None:
            ratio = c["chosen"]["seconds_per_agent"] / old["seconds_per_agent"]
            lines.append(f"| {label} default's seconds per agent against the old default (k-means, 200, 20 steps), "
                         f"validation | 1.00 (aim 0.50) | {ratio:.2f} | {'met' if ratio <= 1 else '**missed**'}"
                         f"{'' if ratio <= 0.5 else ', aim of half missed'} |")
    return lines + [""]


def targets_page() -> list[str]:
    return ["# The issues' targets", "",
            "Generated by `python bench/write_results.py` from the shipped models' results files (docs/results/).", "",
            *reducer_targets_section(), *targets_section()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--summarise-runs", action="store_true", help="refresh *_training.json from the run logs")
    p.add_argument("--output", default="docs/RESULTS.md")
    args = p.parse_args()
    if args.summarise_runs:
        summarise_runs()
    Path(args.output).write_text("\n".join(results_page()))
    Path("docs/BENCHMARKS.md").write_text("\n".join(benchmarks_page()))
    Path("docs/study/TARGETS.md").write_text("\n".join(targets_page()))
    write_readme()
    print(f"written {args.output}, docs/BENCHMARKS.md, docs/study/TARGETS.md and README.md's table and times")


if __name__ == "__main__":
    main()
