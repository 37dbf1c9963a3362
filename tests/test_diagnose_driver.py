"""driver_diagnosis (benchmarks/diagnose_driver.py): the learned driver in perception mixes, tiny budget."""
from __future__ import annotations

from interfuser_lite import driver_diagnosis


def test_diagnosis_runs_the_chosen_mixes_and_tabulates_them():
    result = driver_diagnosis.diagnose(None, "short-00", [0], "dusk", workers=1, max_routes=1, max_steps=40,
                                      progress=False, agents=["interfuser-waypoints", "oracle"])
    assert [m["agent"] for m in result["mixes"]] == ["interfuser-waypoints", "oracle"]
    for mix in result["mixes"]:
        assert mix["end_reasons"] == {"max_steps": 1}
        assert 0 < mix["aggregate"]["mean"]["RC"] < 100
    text = driver_diagnosis.markdown(result)
    assert "model waypoints + true objects" in text and "oracle (all true)" in text and "max_steps 1" in text
