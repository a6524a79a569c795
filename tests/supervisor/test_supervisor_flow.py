"""The supervisor end to end in scripted time: discovery, home, download, an avoidance uploaded
(state file first), the operator's mission restored; no sockets, no sleeps."""

from __future__ import annotations

from companion.core.events import OperatorMissionEvent, RestoreEvent, UploadEvent
from companion.mavlink import messages as m
from companion.mavlink.supervisor import (
    TRANSITIONS,
    BlindState,
    HomeState,
    LinkState,
    Machine,
    MissionState,
    TransferState,
)
from tests.supervisor.harness import Bench, head_on, route, NORTH_ROUTE


def test_connect_download_avoid_and_restore() -> None:
    b = Bench(traffic=head_on())
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    assert b.sup.link_state is LinkState.UP and b.sup.home_state is HomeState.KNOWN
    assert b.sup.mission_state is MissionState.KNOWN
    ev = b.of("operator_mission")[0]
    assert isinstance(ev, OperatorMissionEvent) and ev.items == len(route(NORTH_ROUTE)) and ev.why == "connect"
    assert {c.param1 for c in b.commands(511)} == {33.0, 42.0, 246.0}  # streams asked for
    b.run_until(lambda: b.of("upload"), 60.0, "an avoidance upload")
    up = b.of("upload")[0]
    assert isinstance(up, UploadEvent) and up.verified is True
    assert b.sup.core is not None and b.sup.core.active is not None
    assert b.holds(b.sup.core.active.items)
    # The state file (avoidance active, operator mission) was written before the first byte
    # of the avoidance (a full or a partial write) left.
    writes = ("send:MissionCount", "send:MissionWritePartialList", "send:MissionItemInt")
    first_write = min(i for i, o in enumerate(b.order) if o in writes)
    assert "state" in b.order[:first_write]
    st = b.state_writes[0]
    assert st.avoidance_active
    assert list(st.operator_mission) == list(b.sup.core.operator_items)
    b.run_until(lambda: b.of("restore"), 120.0, "the operator's mission back")
    assert isinstance(b.of("restore")[0], RestoreEvent)
    assert b.holds(route(NORTH_ROUTE)) and b.sup.core.active is None
    assert not b.state_writes[-1].avoidance_active
    assert b.sup.transfer_state is TransferState.IDLE and b.sup.blind_state is BlindState.SEEING
    assert any("operator mission restored" in t for t in b.announced)
    # COLLISION at about 1 Hz while the threat lasted
    assert len(b.sent(m.Collision)) >= 5


def test_transition_table_is_explicit_and_closed() -> None:
    # Every entry maps a state of its own machine to a state of the same machine.
    enums = {Machine.LINK: LinkState, Machine.HOME: HomeState, Machine.MISSION: MissionState,
             Machine.TRANSFER: TransferState, Machine.BLIND: BlindState}
    for (machine, state, trigger), new in TRANSITIONS.items():
        assert isinstance(trigger, str) and trigger
        if machine in enums:
            assert isinstance(state, enums[machine]) and isinstance(new, enums[machine])


def test_shutdown_restores_an_active_avoidance() -> None:
    b = Bench(traffic=head_on())
    b.run_until(lambda: b.of("upload"), 60.0, "an avoidance upload")
    b.shutdown()
    b.run_until(lambda: b.sup.shutdown_complete, 20.0, "the shutdown restore")
    assert b.holds(route(NORTH_ROUTE))
    assert b.of("restore") and not b.state_writes[-1].avoidance_active
    n_cycles = b.sup.counters.cycles
    b.run_for(5.0)
    assert b.sup.counters.cycles == n_cycles  # no decisions after shutdown


def test_state_file_recovery_restores_first_then_rereads() -> None:
    operator = route(NORTH_ROUTE)
    # The vehicle still holds a stale avoidance from a run that died.
    stale = route([(0.0, 0.0, 100.0), (500.0, 300.0, 100.0), (4000.0, 0.0, 100.0)])
    b = Bench(mission=stale, recovered_mission=operator, recovered_resume_seq=2)
    b.run_until(lambda: b.sup.ready and b.sup.mission_state is MissionState.KNOWN and b.of("operator_mission"),
                30.0, "recovery then re-read")
    assert b.kinds().index("restore") < b.kinds().index("operator_mission")
    assert b.holds(operator) and b.ap.current_seq == 2
    assert b.of("operator_mission")[0].why == "after_recovery"
