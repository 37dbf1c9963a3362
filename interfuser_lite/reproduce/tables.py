"""The finished plan as results: ablations.json|md (the paper's layout, ours beside its figures, its
claims checked) and safety_factor.json|png (the paper's Fig. 4)."""
from __future__ import annotations

import json
import subprocess
from dataclasses import asdict
from pathlib import Path

from interfuser_lite import atomic
from interfuser_lite.reproduce.paper import CLAIMS, PAPER, ROWS
from interfuser_lite.reproduce.plan import REPO, Job, Plan, Recipe, _write_json, protocol_text

FORMAT = "interfuser_lite.reproduce"
VERSION = 1


# ----------------------------------------------------------------------------- tables and figure
def _report(jobs: list[Job], recipe: Recipe, label: str, extra: dict) -> dict:
    """The evaluate-report layout (evaluate.evaluate_routes), so lesson 10/11 readers take it as is."""
    from interfuser_lite.world.metrics import aggregate

    results = [j.result for j in jobs]
    return {"agent": jobs[0].spec["agent"], "label": label, "town": recipe.town,
            "routes": sorted({j.spec["route"] for j in jobs}), "seeds": list(recipe.seeds), "weather": recipe.weather,
            "events": True, **extra, "aggregate": aggregate(results), "results": results}


def _cell(key: str, ours: tuple[float, float], paper: tuple[float, float] | None) -> str:
    digits = 2 if key == "IS" or key.endswith("_per_km") else 1
    text = f"{ours[0]:.{digits}f} ± {ours[1]:.{digits}f}"
    return text + (f" ({paper[0]:.{digits}f})" if paper else "")


def claims_table(rows: dict[str, dict]) -> list[tuple[str, str, str]]:
    """(claim, verdict, our figures) for each of CLAIMS whose two rows we have. The verdict is
    "holds", "reversed", or "within noise (one std)" when the means differ by at most the larger std."""
    out = []
    for claim, better, worse, key, higher in CLAIMS:
        if better not in rows or worse not in rows:
            continue
        (mb, sb), (mw, sw) = ((rows[n]["aggregate"]["mean"][key], rows[n]["aggregate"]["std"][key])
                              for n in (better, worse))
        diff = (mb - mw) if higher else (mw - mb)
        if abs(mb - mw) <= max(sb, sw):
            verdict = "within noise (one std)"
        else:
            verdict = "holds" if diff > 0 else "reversed"
        out.append((claim, verdict, f"{better} {mb:.2f} vs {worse} {mw:.2f} {key}"))
    return out


def ablations_md(doc: dict) -> str:
    from interfuser_lite.evaluate import TABLE_COLUMNS

    rows = doc["rows"]
    head = "| | " + " | ".join(t for _k, t in TABLE_COLUMNS) + " |\n| --- |" + " ---: |" * len(TABLE_COLUMNS)
    parts = [f"# The paper's ablations in minitown\n\nMade by `{doc['command']}` at commit {doc['commit']} "
             f"(code version {doc['code']}). Each cell: ours, mean ± std over seeds {doc['recipe']['seeds']}, "
             f"and in brackets the paper's mean (CARLA Town05 Long). {doc['recipe']['town']}, "
             f"{doc['recipe']['routes']} routes, weather {doc['recipe']['weather']}; DS, RC in %, IS in [0, 1], "
             "infractions per km.\n", _protocol_paragraph(doc)]
    for table, title in (("sensors", "Table 2: sensor inputs"), ("design", "Table 3: embeddings, fusion, safety")):
        lines = [f"## {title}\n", head]
        for row in ROWS:
            if row.table != table or row.name not in rows:
                continue
            agg = rows[row.name]["aggregate"]
            cells = [_cell(k, (agg["mean"][k], agg["std"][k]), PAPER[row.name].get(k)) for k, _t in TABLE_COLUMNS]
            lines.append(f"| {row.name} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    budgets = time_budget_table(rows)
    if budgets:
        parts.append(budgets)
    claims = claims_table(rows)
    if claims:
        parts.append("## The paper's claims here\n\n| claim | here | figures |\n| --- | --- | --- |\n"
                     + "\n".join(f"| {c} | {v} | {f} |" for c, v, f in claims) + "\n")
    trained = doc.get("trained", {})
    if trained:
        parts.append("## Trained variants\n\n| variant | start | steps | train wall [min] | val waypoint L1 [m] | "
                     "val detection F1 |\n| --- | --- | ---: | ---: | ---: | ---: |\n"
                     + "\n".join(f"| {v} | {_start(t.get('init'))} | {t['steps']} | {t['wall_s'] / 60:.1f} | "
                                 f"{(t['best'] or {}).get('waypoint_l1_m', float('nan')):.3f} | "
                                 f"{(t['best'] or {}).get('detection_f1', float('nan')):.3f} |"
                                 for v, t in trained.items()) + "\n")
    return "\n".join(parts)


def _start(init: dict | None) -> str:
    """A trained variant's start: from initialisation, or what it took from the checkpoint."""
    if init is None:
        return "initialisation"
    kept = f", {', '.join(init['kept_initialised'])} initialised" if init["kept_initialised"] else ""
    dropped = f", {'/'.join(init['dropped_modules'])} dropped" if init["dropped"] else ""
    return f"checkpoint: {init['loaded']} tensors{kept}{dropped}"


def _protocol_paragraph(doc: dict) -> str:
    """How the rows' models were trained, and what that makes the comparison measure."""
    text = f"Protocol, {doc['protocol']}"
    if doc["recipe"]["init"]:
        return (text + " (the full model too: its rows are the control, trained as much as every other). A module "
                "a variant removes is dropped, a weight whose shape it changes starts from its initialisation "
                "(training/fine_tune.py, `init_partial`). The rows measure what each input or design choice is "
                "worth to a model adapted with the same budget, not to one trained from scratch as in the paper "
                "(`reproduce --from-scratch`).\n")
    return text + ", the same data and recipe for every row, as in the paper.\n"


def time_budget_table(rows: dict[str, dict]) -> str:
    """Markdown: each row's share of simulated time per `time_budget` category and its collisions
    by cause, over all its drives ("" when the drives carry no time budget, as in results made
    before it existed)."""
    from interfuser_lite.driving.time_budget import CATEGORIES, COLLISION_CAUSES, report

    lines = []
    for row in ROWS:
        if row.name not in rows or not all("time_budget" in r for r in rows[row.name]["results"]):
            continue
        rep = report(rows[row.name]["results"], row.name, "", "")
        total, whole = rep["total_s"], sum(rep["total_s"].values()) or 1.0
        lines.append(f"| {row.name} | " + " | ".join(f"{100 * total[k] / whole:.0f}" for k in CATEGORIES) + " | "
                     + " | ".join(str(rep.get("collision_causes", {}).get(c, "-")) for c in COLLISION_CAUSES) + " |")
    if not lines:
        return ""
    columns = [*CATEGORIES, *(f"collisions: {c}" for c in COLLISION_CAUSES)]
    head = ("## Where the time goes (% of simulated time) and why it collided (counts; "
            "`interfuser_lite/driving/time_budget.py`)\n\n| | " + " | ".join(columns) + " |\n| --- |"
            + " ---: |" * len(columns))
    return "\n".join([head, *lines]) + "\n"


def plot_sweep(doc: dict, path: Path) -> None:
    """DS, RC and IS against the safety factor, one line per perception (the paper's Fig. 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for (key, title, scale), ax in zip((("DS", "driving score [%]", 1), ("RC", "route completion [%]", 1),
                                        ("IS", "infraction score [%]", 100)), axes):
        for perception, sweep in doc["sweeps"].items():
            f = sorted(sweep, key=float)
            m = [sweep[x]["aggregate"]["mean"][key] * scale for x in f]
            s = [sweep[x]["aggregate"]["std"][key] * scale for x in f]
            ax.errorbar([100 * float(x) for x in f], m, yerr=s, marker="o", capsize=3, label=perception)
        ax.set(xlabel="safety factor [%]", title=title)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"safety-factor sweep: {doc['recipe']['town']} {doc['recipe']['routes']}, "
                 f"weather {doc['recipe']['weather']}, seeds {doc['recipe']['seeds']}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_results(plan: Plan, out: Path, command: str) -> dict[str, Path]:
    """results/ablations.json|md and results/safety_factor.json|png from the finished plan."""
    recipe = plan.recipe
    meta = {"format": FORMAT, "version": VERSION, "code": plan.code, "commit": _commit(), "command": command,
            "protocol": protocol_text(recipe),
            "recipe": json.loads(json.dumps(asdict(recipe)))}
    written = {}
    if plan.ablations:
        rows = {name: _report(jobs, recipe, name, {"variant": jobs[0].needs,
                                                   "controller": jobs[0].spec["agent_options"]["controller"]})
                for name, jobs in plan.ablations.items()}
        trained = {v: j.result for v, j in plan.trains.items()}
        doc = {**meta, "rows": rows, "trained": trained}
        _write_json(out / "ablations.json", doc)
        md = atomic.write_text(out / "ablations.md", ablations_md(doc))
        written.update(ablations_json=out / "ablations.json", ablations_md=md)
    if plan.sweep:
        sweeps: dict[str, dict] = {}
        for (perception, f), jobs in plan.sweep.items():
            sweeps.setdefault(perception, {})[f"{f:g}"] = _report(jobs, recipe, f"{perception}, factor {f:g}",
                                                                  {"perception": perception, "safety_factor": f})
        doc = {**meta, "sweeps": sweeps}
        _write_json(out / "safety_factor.json", doc)
        plot_sweep(doc, out / "safety_factor.png")
        written.update(safety_factor_json=out / "safety_factor.json", safety_factor_png=out / "safety_factor.png")
    return written
