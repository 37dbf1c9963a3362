"""evaluate.sensor_rig_for: the public way to get the rig `run_route` needs for an agent."""
from __future__ import annotations

from interfuser_lite.evaluate import make_agent, sensor_rig_for


def test_privileged_agents_get_no_rig_and_sensor_agents_an_on_demand_one():
    assert sensor_rig_for(make_agent("expert")) is None
    assert sensor_rig_for(make_agent("oracle")) is None

    class SensorAgent:
        observation_kind = "sensors"

        def wants_sensors(self, t_s):
            return t_s < 1.0

    rig = sensor_rig_for(SensorAgent())
    assert rig is not None and callable(rig)
