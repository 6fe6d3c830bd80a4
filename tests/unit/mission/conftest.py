"""A small world and a mission harness around the in-process FakeVehicle."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import pytest

from flightstack.core.clock import ManualClock
from flightstack.core.types import Pose, RangeScan, Setpoint
from flightstack.estimation import FilteredPose
from flightstack.mapping import MapperConfig, OccupancyGrid
from flightstack.mission import (
    DecisionRecord,
    MissionConfig,
    MissionContext,
    MissionExecutive,
    MissionState,
    Outcome,
)
from flightstack.mission.config import MapConfig, SelectionConfig
from flightstack.transport.fake import FakeVehicle
from flightstack.transport.fake_model import FakeConfig
from flightstack.transport.fake_world import RoomWorld

SIDE_M = 4.0
WORLD = RoomWorld(
    -2.0, 2.0, -2.0, 2.0, poles=((0.6, 0.7, 0.12), (-0.7, -0.3, 0.12), (1.0, -1.0, 0.1))
)


@dataclass
class Recorder:
    """Collects what the executive reports."""

    states: list[tuple[float, MissionState, MissionState, Outcome, str]] = field(
        default_factory=list
    )
    decisions: list[DecisionRecord] = field(default_factory=list)
    scans_by_state: dict[str, int] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    setpoints: int = 0
    current: str = "preflight"

    def on_state(
        self, t_s: float, old: MissionState, new: MissionState, outcome: Outcome, reason: str
    ) -> None:
        self.states.append((t_s, old, new, outcome, reason))
        self.current = new.value

    def on_pose(self, t_s: float, estimate: FilteredPose, raw: Pose | None) -> None:
        pass

    def on_scan(self, t_s: float, scan: RangeScan, pose: Pose) -> None:
        self.scans_by_state[self.current] = self.scans_by_state.get(self.current, 0) + 1

    def on_decision(self, record: DecisionRecord) -> None:
        self.decisions.append(record)

    def on_map(self, t_s: float, grid: OccupancyGrid) -> None:
        pass

    def on_setpoint(self, t_s: float, setpoint: Setpoint) -> None:
        self.setpoints += 1

    def on_message(self, t_s: float, level: int, text: str) -> None:
        self.messages.append(text)

    def path(self) -> list[MissionState]:
        return [MissionState.PREFLIGHT] + [s[2] for s in self.states]


@dataclass
class Harness:
    clock: ManualClock
    fake: FakeVehicle
    ctx: MissionContext
    ex: MissionExecutive
    rec: Recorder

    def run(self, until: Callable[[Harness], bool] | None = None, max_s: float = 400.0) -> None:
        """Tick at 20 Hz until DONE, ``until`` holds, or ``max_s`` of vehicle time."""
        end = self.clock.now_s() + max_s
        while not self.ex.is_done and self.clock.now_s() < end:
            self.ex.tick(self.clock.now_s())
            if until is not None and until(self):
                return
            self.fake.clock.sleep_s(0.05)

    def run_to(self, state: MissionState, max_s: float = 200.0) -> None:
        self.run(lambda h: h.ex.state is state, max_s)
        assert self.ex.state is state, (self.ex.state, self.rec.path()[-6:])


def mission_config(**overrides: object) -> MissionConfig:
    base: dict[str, object] = {
        "map": MapConfig(side_m=SIDE_M),
        "mapper": MapperConfig(max_range_m=1.5),
        "sensor_range_m": 1.5,
        "selection": SelectionConfig(selector="nearest", model_path=None),
    }
    base.update(overrides)
    return MissionConfig.for_profile("default", **base)


@pytest.fixture
def make_harness() -> Callable[..., Harness]:
    def make(
        config: MissionConfig | None = None, fake_config: FakeConfig | None = None, **ctx_kw: object
    ) -> Harness:
        clock = ManualClock()
        fake = FakeVehicle(clock, fake_config or FakeConfig(start_x=-1.3, start_y=-1.3), WORLD)
        fake.connect()
        rec = Recorder()
        ctx = MissionContext(config or mission_config(), fake, observer=rec, **ctx_kw)  # type: ignore[arg-type]
        return Harness(clock, fake, ctx, MissionExecutive(ctx), rec)

    return make
