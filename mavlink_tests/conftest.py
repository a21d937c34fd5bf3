"""Fixtures of the end-to-end tests: a process group torn down after every test (every process a test
starts is killed and reaped, even on failure) and a one-time numba warm-up, so that no test pays
the first compilation of the sim's kernels inside its time bound; the real-autopilot SITL fixtures
(``px4_dir``, ``ardupilot_dir``: the builds or a skip with the reason; ``sitl``: a factory of SITL
runs, each in its own namespace and run folder, all stopped after the test)."""
from __future__ import annotations


import pytest

from fc_testbed.harness import ProcessGroup, warm_sim_kernels


@pytest.fixture(scope="session")
def numba_warm():
    """Compile (or load) the sim's numba kernels once per session, outside the tests' timeouts."""
    warm_sim_kernels(timeout_s=600.0, echo=False)
    return True


@pytest.fixture
def procs(tmp_path, numba_warm):
    group = ProcessGroup(tmp_path / "procs")
    try:
        yield group
    finally:
        group.stop_all()


# ---------------------------------------------------------------- real autopilot SITLs (fc_testbed/sitl/)
@pytest.fixture(scope="session")
def sitl_namespaces():
    """Skip (with the reason) where private network namespaces cannot be made."""
    from fc_testbed.sitl import namespaces_available
    ok, why = namespaces_available()
    if not ok:
        pytest.skip(f"SITL needs private network namespaces: {why}")
    return True


@pytest.fixture(scope="session")
def px4_dir(sitl_namespaces):
    """PX4_SITL_DIR (bin/px4, etc/) or a skip saying why (a failure under CI: conftest.py at the root)."""
    from fc_testbed.sitl import find_px4
    d, why = find_px4()
    if d is None:
        pytest.skip(f"PX4 SITL not available: {why}")
    return d


@pytest.fixture(scope="session")
def ardupilot_dir(sitl_namespaces):
    """ARDUPILOT_SITL_DIR (bin/arducopter, copter.parm) or a skip saying why."""
    from fc_testbed.sitl import find_ardupilot
    d, why = find_ardupilot()
    if d is None:
        pytest.skip(f"ArduPilot SITL not available: {why}")
    return d


class SitlFactory:
    """``sitl.px4(**kw)`` / ``sitl.ardupilot(**kw)``: a started autopilot in its own namespace and run
    folder under the test's tmp_path (``<tmp>/<name>``; records stay there after the test). Every
    run, its watchers and its namespace are stopped at teardown, even when the test fails; the
    autopilot's last output lines are attached to a failing test's report.

    ``target`` "personality" (a row of ``markers.sitl_targets``): ``sitl.ardupilot(**kw)`` starts
    fc-sim's ArduPilot personality instead (sitl.ArduPilotPersonality: the same interface, no build,
    no namespace), so that the test's body flies it unchanged; ``px4()`` and the serial links are
    not offered there."""

    def __init__(self, request, tmp_path, target: str = "build"):
        from fc_testbed.harness import ProcessGroup
        if target not in ("build", "personality"):
            raise ValueError(f"sitl target {target!r}: 'build' or 'personality'")
        self.request = request
        self.tmp_path = tmp_path
        self.target = target
        self.group = ProcessGroup(tmp_path / "sitl-procs")
        self.runs: list = []
        self.ptys: list = []

    @property
    def personality(self) -> bool:
        return self.target == "personality"

    def _dir(self, name: str):
        d = self.tmp_path / name
        if d.exists():
            raise FileExistsError(f"{d}: one run per name")
        return d

    def px4(self, name: str = "px4", **kw):
        if self.personality:
            raise RuntimeError("a personality row flies fc-sim's ArduPilot personality only (no PX4 row of its own)")
        from fc_testbed.sitl import Px4Sitl
        run = Px4Sitl(self.group, self._dir(name), self.request.getfixturevalue("px4_dir"), **kw)
        self.runs.append(run)
        return run.start()

    def ardupilot(self, name: str = "ardupilot", **kw):
        if self.personality:
            from fc_testbed.sitl import ArduPilotPersonality
            run = ArduPilotPersonality(self.group, self._dir(name), **kw)
            self.runs.append(run)
            return run.start()
        from fc_testbed.sitl import ArduPilotSitl
        run = ArduPilotSitl(self.group, self._dir(name), self.request.getfixturevalue("ardupilot_dir"), **kw)
        self.runs.append(run)
        return run.start()

    def ardupilot_over_pty(self, baud: int, name: str = "ardupilot", throttle: bool = True, **kw):
        """ArduPilot with ``--serial0 uart:/dev/pts/N:BAUD`` on one end of a bridged pty pair (no UDP
        MAVLink port); ``run.client_device`` is the other end in pymavlink's ``DEVICE,BAUD`` form, for
        the daemon (``--connect /dev/pts/M,BAUD``). ``throttle``: the bridge moves at most baud/10
        bytes/s each way (a pty alone ignores the baud rate); ``run.pty`` has the byte counts."""
        if self.personality:
            raise RuntimeError("fc-sim's links are UDP only: no serial link for the ArduPilot personality")
        from fc_testbed.sitl import open_pty_pair
        pair = open_pty_pair(baud if throttle else None)
        self.ptys.append(pair)
        kw.setdefault("serial1", None)
        run = self.ardupilot(name, serial0=f"uart:{pair.autopilot_path}:{baud}", **kw)
        run.pty = pair
        run.client_device = f"{pair.client_path},{baud}"
        return run

    ptys: list

    def close(self) -> list[str]:
        problems = []
        for run in reversed(self.runs):
            try:
                run.stop()
            except Exception as exc:  # noqa: BLE001 - teardown must reach every run
                problems.append(f"{run.kind}: {exc}")
        self.group.stop_all()
        for pair in self.ptys:
            pair.close()
        return problems


@pytest.fixture
def sitl(request, tmp_path):
    """The SITL factory; parametrised indirectly (``markers.sitl_targets``) it is the target of the
    row: "build" (the real autopilots) or "personality" (fc-sim's ArduPilot personality, after the
    sim kernels' warm-up: outside the test's time bound)."""
    f = SitlFactory(request, tmp_path, getattr(request, "param", "build"))
    if f.personality:
        request.getfixturevalue("numba_warm")
    try:
        yield f
    finally:
        failed = getattr(request.node, "rep_call", None)
        if failed is not None and failed.failed:
            for run in f.runs:
                request.node.add_report_section("call", f"{run.kind} output (last lines)", run.log_tail(40))
        problems = f.close()
        assert not problems, problems


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call":
        item.rep_call = rep
