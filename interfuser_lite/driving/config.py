"""DrivingConfig: what an agent with the safety controller drives with, written once.

One frozen, validated dataclass. Its fields are the `drive` and `evaluate` options (flag, help and
choices in each field's metadata; `options.add_options` makes the CLI from them, as `train`'s from
`TrainConfig`), `agent.InterFuserAgent` and the factories of `evaluate.AGENTS` take it, and a
`reproduce` job stores it as a dict that `from_options` reads back (a name it does not know is an
error that lists the valid ones). A bad value raises one ValueError naming the option and its range.

The safety factor f of the paper's appendix acts in two places, both made here: the LP's speed
limit v_max = 6.5 / f (`lp_params`) and the margin s_bar = 2 f [m] subtracted from the safe
distances (`controller_config`, with the LP's form and solver, the deadlock timeouts and the curve
limit). Which perception an agent drives with is its name's (`evaluate.AGENTS`: interfuser, oracle,
and the diagnosis mixes), not an option, so that no config can contradict the agent it is given to.
The two momenta (density, traffic) are temporal filters of the perception outputs that the paper does
not have; their default 0 drives on each perception step alone, as the paper does.
"""
from __future__ import annotations

import math
import typing
from dataclasses import dataclass, fields
from typing import Any, Mapping

from interfuser_lite.driving.safe_distance import S_BAR_M
from interfuser_lite.driving.safety_controller import SPEED_RULES, ControllerConfig
from interfuser_lite.driving.safety_lp import V_MAX_MPS, Form, LPParams, Solver
from interfuser_lite.options import check_names, flag_of, opt

DRIVING = "driving (DrivingConfig): how interfuser, oracle and the diagnosis mixes drive"


@dataclass(frozen=True)
class DrivingConfig:
    """How an agent with the safety controller drives. Every field with a flag is the option
    `--field-name` of `drive` and `evaluate` (its help, choices and default written once, here);
    the record fields have none (`drive --mind-map` sets them)."""

    checkpoint: str | None = opt(None, "model checkpoint of the learned agents (None: the committed pretrained "
                                       "file); the oracle reads none", group=DRIVING)
    controller: str = opt("lp", "speed rule of the safety controller: lp (the paper's LP), reference (after the "
                                "reference agent, which has no LP), none (no safety controller; safety_controller.py)",
                          choices=SPEED_RULES, group=DRIVING)
    safety_factor: float = opt(1.0, "f of the paper's appendix: margin s_bar = 2 f m, speed limit v_max = 6.5 / f "
                                    "m/s", group=DRIVING)
    lp_form: str = opt("paper", "the LP as the appendix writes it (paper), or its symbols read in their physical "
                                "units (consistent: a much gentler car; safety_lp.py)",
                       choices=typing.get_args(Form), group=DRIVING)
    lp_solver: str = opt("closed", "the LP's exact closed form (about a microsecond) or cvxpy (about a "
                                   "millisecond; the same answer)", choices=typing.get_args(Solver), group=DRIVING)
    deadlock_timeouts: bool = opt(True, "without the reference agent's escapes from a standstill (pushed forward "
                                        "after 60 s stopped; a light 'red' for 50 s ignored 4 s; safety_controller.py) "
                                        "(deadlock_timeouts: %(default)s without the flag)",
                                  flag="--no-deadlock-timeouts", group=DRIVING)
    curve_lat_acc: float | None = opt(None, "cap the desired speed on curves of the predicted path so that the "
                                            "lateral acceleration stays below A m/s^2 (not in the paper; the expert "
                                            "drives curves at 2; None: no cap)", metavar="A", group=DRIVING)
    density_momentum: float = opt(0.0, "drive on a moving average of the object density maps, avg = M avg + (1 - M) "
                                       "new, reset at each route start (not in the paper, whose agent drives on each "
                                       "map alone: 0; the maps are ego-frame and averaged without motion "
                                       "compensation, so keep M small; agent.py)", metavar="M", group=DRIVING)
    traffic_momentum: float = opt(0.0, "the same moving average for the three traffic probabilities (light not "
                                       "green, stop sign, junction); 0: each step's own, the paper's", metavar="M",
                                  group=DRIVING)
    # (None, from Python only: torch's default)
    threads: int | None = opt(1, "torch threads per process of the learned agents (1: a batch-1 forward gains "
                                 "little from more, and threads that spin on a core another process holds slow it "
                                 "down badly)", group=DRIVING)
    keep_records: bool = opt(False, "keep one safety_controller.StepRecord per step in agent.records "
                             "(the safety mind map)",
                             flag="")
    keep_views: bool = opt(False, "also keep the model's camera views (uint8, for drawing) in agent.views",
                           flag="")
    views_every: int = opt(1, "keep the views of every N-th record only (None in between: memory)", flag="")
    device: str = opt("cpu", "torch device of the model", flag="")

    def __post_init__(self) -> None:
        for f in fields(self):
            choices = f.metadata["argparse"].get("choices")
            if choices is not None and getattr(self, f.name) not in choices:
                raise ValueError(f"{_name(f.name)} must be one of {', '.join(choices)}, got {getattr(self, f.name)!r}")
        if not (_real(self.safety_factor) and math.isfinite(self.safety_factor) and self.safety_factor > 0):
            raise ValueError(f"{_name('safety_factor')} must be a finite number > 0 (1 is the paper's; s_bar = 2 f, "
                             f"v_max = 6.5 / f), got {self.safety_factor!r}")
        if self.curve_lat_acc is not None and not (_real(self.curve_lat_acc) and math.isfinite(self.curve_lat_acc)
                                                   and self.curve_lat_acc > 0):
            raise ValueError(f"{_name('curve_lat_acc')} must be a finite number > 0 [m/s^2] (leave it out for no "
                             f"curve limit), got {self.curve_lat_acc!r}")
        for name in ("density_momentum", "traffic_momentum"):
            m = getattr(self, name)
            if not (_real(m) and 0 <= m < 1):
                raise ValueError(f"{_name(name)} must be a number in [0, 1) (0: no filter, the paper's), got {m!r}")
        if self.threads is not None and not (_whole(self.threads) and self.threads >= 1):
            raise ValueError(f"{_name('threads')} must be a whole number >= 1 (1: batch-1 inference), "
                             f"got {self.threads!r}")
        if not (_whole(self.views_every) and self.views_every >= 1):
            raise ValueError(f"{_name('views_every')} must be a whole number >= 1, got {self.views_every!r}")
        for name in ("deadlock_timeouts", "keep_records", "keep_views"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{_name(name)} must be True or False, got {getattr(self, name)!r}")
        for name in ("checkpoint", "device"):
            value = getattr(self, name)
            if not (isinstance(value, str) and value or value is None and name == "checkpoint"):
                raise ValueError(f"{_name(name)} must be a path string" + (" or None" if name == "checkpoint" else "")
                                 + f", got {value!r}")

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> DrivingConfig:
        """The config of a dict of options (a reproduce job's spec, a script's settings); an unknown
        name is a ValueError that lists the valid ones."""
        check_names(cls, options, "driving option")
        return cls(**options)

    def lp_params(self) -> LPParams:
        """The LP's constants: the paper's, with v_max = 6.5 / f [m/s] (f the safety factor)."""
        return LPParams(v_max=V_MAX_MPS / self.safety_factor)

    def controller_config(self) -> ControllerConfig:
        """The safety controller's settings: the paper's gains, the margin s_bar = 2 f [m], the LP's form
        and solver, the deadlock timeouts, and the curve limit of the desired speed (the LP's too)."""
        return ControllerConfig(s_bar_m=S_BAR_M * self.safety_factor, lp_form=self.lp_form, lp_solver=self.lp_solver,
                                deadlock_timeouts=self.deadlock_timeouts, curve_lat_acc_mps2=self.curve_lat_acc,
                                curve_limit_lp=self.curve_lat_acc is not None)


def _name(field_name: str) -> str:
    """How a message names a field: its flag `--field-name` where it has one (what a CLI user typed),
    else its name (a switch's flag, `--no-...`, names the opposite value)."""
    flag = flag_of(next(f for f in fields(DrivingConfig) if f.name == field_name))
    return flag if flag == f"--{field_name.replace('_', '-')}" else field_name


def _real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _whole(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)
