"""CLI drive / evaluate on tiny budgets; registry and bad input (interfuser_lite/evaluate.py)."""
from __future__ import annotations

import json

import pytest

from interfuser_lite import evaluate as ev
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.world.expert import NaiveAgent


def test_drive_writes_metrics_gif_and_png(tmp_path):
    r = ev.drive("town01", "short-00", "expert", seed=0, out=tmp_path, max_steps=60, gif_every=20)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["route"] == "short-00" and m["agent"] == "expert" and m == json.loads(json.dumps(r.metrics))
    assert (tmp_path / "drive.gif").stat().st_size > 1000
    assert (tmp_path / "last_frame.png").read_bytes()[:4] == b"\x89PNG"
    assert not list(tmp_path.glob("*.tmp*"))


def test_evaluate_writes_results_table(tmp_path):
    rep = ev.evaluate_routes("naive", "town05", "short-00,short-01", [0, 1], tmp_path, max_steps=80, progress=False)
    assert len(rep["results"]) == 4 and set(rep["aggregate"]["per_seed"]) == {0, 1}
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["aggregate"]["mean"]["DS"] == pytest.approx(rep["aggregate"]["mean"]["DS"])
    md = (tmp_path / "results.md").read_text()
    for col in ("DS", "RC", "IS", "Coll. static", "Coll. pedestrian", "Coll. vehicle", "Red light", "Agent blocked"):
        assert col in md
    assert "| naive |" in md and "±" in md


def test_cli_drive_prints_one_json_line(tmp_path, capsys):
    from interfuser_lite.__main__ import main

    assert main(["drive", "--town", "town01", "--route", "short-00", "--agent", "naive", "--max-steps", "40",
                 "--no-animation", "--out", str(tmp_path)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 1 and json.loads(lines[0])["agent"] == "naive"


@pytest.mark.parametrize("argv, names", [
    (["drive", "--agent", "nobody"], "expert"),
    (["drive", "--town", "town42"], "town05"),
    (["drive", "--route", "short-99"], "short-00"),
    (["drive", "--weather", "sandstorm"], "clear_noon"),
    (["evaluate", "--routes", "medium"], "short-00"),
    (["evaluate", "--seeds", "a,b"], "0,1,2"),
])
def test_bad_names_list_the_valid_ones(argv, names, capsys, tmp_path):
    from interfuser_lite.__main__ import main

    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and names in err


def test_registry_accepts_new_agents():
    ev.register_agent("slow_naive", lambda driving: NaiveAgent(speed_mps=2.0))
    try:
        assert ev.make_agent("slow_naive").speed_mps == 2.0
    finally:
        ev.AGENTS.pop("slow_naive")
    with pytest.raises(ValueError, match="expert, .*naive"):
        ev.make_agent("nobody")


def test_parallel_evaluate_matches_serial():
    kw = dict(agent_name="expert", town="town01", routes="short-00,short-01", seeds=[0], max_steps=60,
              progress=False)
    assert ev.evaluate_routes(**kw, workers=2)["results"] == ev.evaluate_routes(**kw, workers=1)["results"]


def test_no_deadlock_timeouts_reaches_the_controller_and_names_the_row(tmp_path, monkeypatch, capsys):
    from interfuser_lite.__main__ import main

    made = []
    real = ev.AGENTS["oracle"]
    monkeypatch.setitem(ev.AGENTS, "oracle", lambda driving: made.append(real(driving)) or made[-1])
    assert ev.make_agent("oracle").controller.timeouts is not None          # on by default
    assert main(["evaluate", "--agent", "oracle", "--routes", "short-00", "--seeds", "0", "--max-steps", "20",
                 "--no-deadlock-timeouts", "--out", str(tmp_path)]) == 0
    assert made[-1].controller.timeouts is None
    assert "oracle (lp, no deadlock timeouts)" in capsys.readouterr().out


def test_curve_limit_reaches_the_controller_and_names_the_row(tmp_path, monkeypatch, capsys):
    from interfuser_lite.__main__ import main

    made = []
    real = ev.AGENTS["oracle"]
    monkeypatch.setitem(ev.AGENTS, "oracle", lambda driving: made.append(real(driving)) or made[-1])
    cfg = ev.make_agent("oracle").controller.cfg
    assert cfg.curve_lat_acc_mps2 is None and not cfg.curve_limit_lp      # off by default (the paper)
    assert main(["evaluate", "--agent", "oracle", "--routes", "short-00", "--seeds", "0", "--max-steps", "20",
                 "--curve-lat-acc", "2", "--out", str(tmp_path)]) == 0
    cfg = made[-1].controller.cfg
    assert cfg.curve_lat_acc_mps2 == 2.0 and cfg.curve_limit_lp              # the LP's speed is capped too
    assert "oracle (lp, curve limit 2 m/s²)" in capsys.readouterr().out
    with pytest.raises(ValueError, match="--curve-lat-acc must be a finite number > 0"):
        DrivingConfig(curve_lat_acc=0.0)


def test_every_cli_driving_option_reaches_the_agent(tmp_path, monkeypatch):
    """drive's generated options arrive in the agent's DrivingConfig unchanged, and --mind-map adds the records."""
    from interfuser_lite.__main__ import main

    made = []
    real = ev.AGENTS["oracle"]
    monkeypatch.setitem(ev.AGENTS, "oracle", lambda driving: made.append(real(driving)) or made[-1])
    assert main(["drive", "--agent", "oracle", "--route", "short-00", "--max-steps", "4", "--no-animation",
                 "--controller", "reference", "--safety-factor", "1.25", "--lp-form", "consistent", "--lp-solver",
                 "cvxpy", "--no-deadlock-timeouts", "--curve-lat-acc", "1.5", "--threads", "2", "--mind-map",
                 "--checkpoint", "unused.pt", "--out", str(tmp_path)]) == 0
    assert made[-1].driving == DrivingConfig(checkpoint="unused.pt", controller="reference", safety_factor=1.25,
                                             lp_form="consistent", lp_solver="cvxpy", deadlock_timeouts=False,
                                             curve_lat_acc=1.5, threads=2, keep_records=True, keep_views=True,
                                             views_every=ev.GIF_EVERY_STEPS)
