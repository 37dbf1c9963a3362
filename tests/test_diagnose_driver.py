"""benchmarks/diagnose_driver.py: the learned driver evaluated in perception mixes, on a tiny budget."""
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import diagnose_driver  # noqa: E402 - a script of benchmarks/, importable once its folder is on the path


def test_diagnosis_runs_the_chosen_mixes_and_tabulates_them():
    result = diagnose_driver.diagnose(None, "short-00", [0], "dusk", workers=1, max_routes=1, max_steps=40,
                                      progress=False, agents=["interfuser-waypoints", "oracle"])
    assert [m["agent"] for m in result["mixes"]] == ["interfuser-waypoints", "oracle"]
    for mix in result["mixes"]:
        assert mix["end_reasons"] == {"max_steps": 1}
        assert 0 < mix["aggregate"]["mean"]["RC"] < 100
    text = diagnose_driver.markdown(result)
    assert "model waypoints + true objects" in text and "oracle (all true)" in text and "max_steps 1" in text
