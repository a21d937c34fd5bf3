"""The Dockerfile built and its image run, here: no Docker engine, but podman builds it (chroot
isolation) on a Debian bookworm base made by mmdebstrap, and buildah runs commands inside it.

Checked inside the image: ``fc-companion --help`` and ``fc-sim --help``; the non-root user (uid
10001); a short lockstep flight (fc-sim + fc-companion run, torque mode, 2 s hover, over 127.0.0.1)
flown to "mission flown; landed"; and that no numba kernel compiles when fc-sim starts (numba's
cache log: every kernel loaded from the image's NUMBA_CACHE_DIR, none saved, i.e. none compiled).

Cost: the base tarball is cached under ~/.cache/fc-docker (``FC_DOCKER_CACHE``), one per day;
podman's layer cache keeps the dependency layer (it changes only with pyproject.toml and
constraints.txt), so a build after a source edit reinstalls the project and re-runs the warm-up
(~1.5 min on the 2-core VM), an unchanged tree builds from cache in seconds.
Marked ``docker`` (skipped where podman, buildah or mmdebstrap is missing; .ci/run installs them)
and ``slow``.
"""
from __future__ import annotations

import os
import shutil
import ssl
import subprocess
import time
from pathlib import Path

import pytest

from fc_common.net import free_udp_ports

REPO = Path(__file__).resolve().parent.parent
TOOLS = ("podman", "buildah", "mmdebstrap")
MISSING = [t for t in TOOLS if shutil.which(t) is None]
IMAGE = "localhost/fc-companion:test"
BUILD_STAGE = "localhost/fc-companion-build:test"       # the Dockerfile's build stage: its layers are the next build's cache
CACHE = Path(os.environ.get("FC_DOCKER_CACHE", Path.home() / ".cache" / "fc-docker"))

pytestmark = [pytest.mark.docker, pytest.mark.slow, pytest.mark.timeout(1800),
              pytest.mark.xdist_group("docker"),          # one worker runs them all (make test: --dist loadgroup)
              pytest.mark.skipif(bool(MISSING), reason=f"not installed: {', '.join(MISSING)} "
                                                       "(apt-get install podman buildah mmdebstrap)")]

FLIGHT_SH = r"""
set -u
printf 'kind: hover\nduration_s: 2.0\nhover: {pos_m: [0.0, 0.5, 0.5]}\n' > /tmp/hover.yaml
NUMBA_DEBUG_CACHE=1 fc-sim --config /app/configs/sim_paper.yaml --lockstep --link api=127.0.0.1:$1 \
    --link gcs=127.0.0.1:$2 --log-dir /tmp/simlog --log-level warning > /tmp/sim.out 2>&1 &
SIM=$!
timeout 120 fc-companion --log-level warning run --connect udpin:127.0.0.1:$1 --mode torque --lockstep \
    --trajectory /tmp/hover.yaml --log-dir /tmp/run > /tmp/run.out 2>&1
rc=$?
kill -TERM $SIM; wait $SIM; src=$?
echo "daemon_exit=$rc sim_exit=$src uid=$(id -u)"
echo "--- sim"; cat /tmp/sim.out
echo "--- daemon"; cat /tmp/run.out
"""


_CHILDREN: list[subprocess.Popen] = []


def _run(cmd, timeout=900, **kw) -> subprocess.CompletedProcess:
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    _CHILDREN.append(p)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise
    finally:
        _CHILDREN.remove(p)
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def stop_background_build() -> None:
    for p in list(_CHILDREN):
        if p.poll() is None:
            p.kill()


def _check(cmd, timeout=900, **kw) -> str:
    r = _run(cmd, timeout, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def base_image() -> str:
    """localhost/fc-debian-base:bookworm-YYYYMMDD: mmdebstrap's minbase bookworm with python3, venv and
    CA certificates, made once a day (the tarball cached under CACHE, older ones removed)."""
    day = time.strftime("%Y%m%d")
    tag = f"localhost/fc-debian-base:bookworm-{day}"
    if _run(["podman", "image", "exists", tag]).returncode == 0:
        return tag
    CACHE.mkdir(parents=True, exist_ok=True)
    tar = CACHE / f"debian-bookworm-{day}.tar"
    if not tar.exists():
        tmp = tar.with_name(tar.stem + ".part.tar")          # mmdebstrap: the format from the suffix
        _check(["mmdebstrap", "--variant=minbase", "--include=python3,python3-venv,ca-certificates", "bookworm",
                str(tmp)], timeout=900)
        tmp.rename(tar)
    for old in CACHE.glob("debian-bookworm-*.tar"):
        if old != tar:
            old.unlink()
    _check(["podman", "import", str(tar), tag], timeout=300)
    return tag


def _trust_args(tmp: Path) -> list[str]:
    """Where this machine reaches PyPI through a TLS-intercepting proxy, its CA bundle (and a pip.conf
    pointing pip at it) is mounted into the build's RUN steps only: nothing of it lands in the image."""
    bundle = os.environ.get("PIP_CERT") or os.environ.get("SSL_CERT_FILE") or ssl.get_default_verify_paths().cafile
    if not bundle or not Path(bundle).is_file():
        return []
    conf = tmp / "pip.conf"
    conf.write_text("[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n")
    return ["-v", f"{Path(bundle).resolve()}:/etc/ssl/certs/ca-certificates.crt:ro", "-v", f"{conf}:/etc/pip.conf:ro"]


def build_image(tmp: Path) -> str:
    t0 = time.monotonic()
    base = base_image()
    t1 = time.monotonic()
    build = ["podman", "build", "--isolation", "chroot", *_trust_args(tmp), "--build-arg", f"BASE={base}"]
    _check([*build, "-t", IMAGE, str(REPO)], timeout=1500)
    # the build stage tagged as well (every step from the cache: seconds). Untagged, its layers are
    # dangling once the image is built, and the fixture's prune removed them: the next run reinstalled
    # every dependency (pip, ~700 MB) where its cached layer would do; the suite's last minutes waited
    # on that build. Tagged, the dependencies' layer stays until pyproject.toml, the lock or the base
    # (one a day) changes, and the prune removes only what a newer build replaced.
    _check([*build, "--target", "build", "-t", BUILD_STAGE, str(REPO)], timeout=600)
    t2 = time.monotonic()
    print(f"\ndocker: base image {t1 - t0:.1f} s, build {t2 - t1:.1f} s")
    return IMAGE


_BACKGROUND: dict = {}


def _build_dir() -> Path:
    """Where the build of this test run is coordinated: one folder per run, shared by pytest-xdist's
    workers (they have the same PYTEST_XDIST_TESTRUNUID), so that one of them builds and the others wait."""
    import tempfile
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
    d = Path(tempfile.gettempdir()) / f"fc-docker-build-{run}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def start_background_build(config) -> None:
    """Called by the root conftest once the tests are collected: the build runs on a thread while
    the other tests run (the docker tests are ordered last); the ``image`` fixture waits for it.
    Under pytest-xdist every worker collects and calls this: the first to take the run's lock file
    builds (and holds the lock until the build ends, writing its result beside it), the others do not."""
    import fcntl
    import threading
    if MISSING or _BACKGROUND:
        return
    d = _build_dir()
    lock = open(d / "lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        _BACKGROUND["elsewhere"] = d             # another worker builds: the fixture waits for its result
        return
    if (d / "result").exists():                  # built earlier in this run (a worker restarted)
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()
        _BACKGROUND["elsewhere"] = d
        return

    def build():
        try:
            _BACKGROUND["image"] = build_image(d)
            (d / "result").write_text("ok\n")
        except BaseException as exc:  # noqa: BLE001 - handed to the fixture, which fails the tests
            _BACKGROUND["error"] = exc
            (d / "result").write_text(f"error: {type(exc).__name__}: {exc}"[:4000])
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()

    th = threading.Thread(target=build, name="docker-build", daemon=True)
    _BACKGROUND["thread"] = th
    th.start()


def _wait_elsewhere(d: Path, timeout_s: float = 1500.0) -> bool:
    """Wait for another worker's build (its lock released); True when it reported success."""
    import fcntl
    t0 = time.monotonic()
    with open(d / "lock", "w") as lock:
        while True:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                assert time.monotonic() - t0 < timeout_s, f"the image build of another worker did not finish ({d})"
                time.sleep(1.0)
        fcntl.flock(lock, fcntl.LOCK_UN)
    r = (d / "result").read_text() if (d / "result").exists() else ""
    assert not r.startswith("error"), f"the image build failed: {r}"
    return r.startswith("ok")


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    th = _BACKGROUND.get("thread")
    if th is not None:
        th.join(1500)
        if "error" in _BACKGROUND:
            raise _BACKGROUND["error"]
        assert "image" in _BACKGROUND, "the background image build did not finish"
    elif "elsewhere" not in _BACKGROUND or not _wait_elsewhere(_BACKGROUND["elsewhere"]):
        build_image(tmp_path_factory.mktemp("docker"))      # no build started (or its worker died): here
    yield IMAGE
    _run(["podman", "image", "prune", "-f"], timeout=300)       # the previous builds' dangling layers


@pytest.fixture
def container(image):
    name = _check(["buildah", "from", image]).strip().splitlines()[-1]
    try:
        yield name
    finally:
        _run(["buildah", "rm", name], timeout=120)


def _inside(ctr: str, *cmd: str, timeout=300) -> subprocess.CompletedProcess:
    return _run(["buildah", "run", "--isolation", "chroot", ctr, "--", *cmd], timeout)


def test_help_and_non_root_user(container):
    for tool in ("fc-companion", "fc-sim"):
        r = _inside(container, tool, "--help")
        assert r.returncode == 0 and r.stdout.startswith(f"usage: {tool}"), (tool, r.stdout[:300], r.stderr[-1000:])
    r = _inside(container, "id", "-u")
    assert r.returncode == 0 and r.stdout.strip() == "10001"
    # the default command is the daemon; the installed package is not writable by that user
    r = _inside(container, "python", "-c", "import os, fc_sim; print(os.access(os.path.dirname(fc_sim.__file__), os.W_OK))")
    assert r.stdout.strip() == "False", r.stderr[-1000:]


def test_lockstep_flight_in_the_image_compiles_nothing(container, tmp_path):
    script = tmp_path / "flight.sh"
    script.write_text(FLIGHT_SH)
    _check(["buildah", "copy", container, str(script), "/tmp/flight.sh"])
    api, gcs = free_udp_ports(2)               # chroot isolation: the host's network namespace
    r = _inside(container, "sh", "/tmp/flight.sh", str(api), str(gcs), timeout=240)
    out = r.stdout
    head, _, rest = out.partition("--- sim")
    sim_out, _, daemon_out = rest.partition("--- daemon")
    assert "daemon_exit=0 sim_exit=0 uid=10001" in head, out[-4000:]
    assert "mission: exit 0 - mission flown; landed" in daemon_out, daemon_out[-3000:]
    # numba's cache log of the sim: nothing compiled (a compilation saves its result: "data saved"),
    # and the kernels came from the cache the image's build wrote
    saved = [ln for ln in sim_out.splitlines() if ln.startswith("[cache] data saved")]
    assert not saved, saved
    loaded = {ln.split("/")[-1].split("-")[0] for ln in sim_out.splitlines()
              if ln.startswith("[cache] data loaded from '/tmp/numba-cache/")}
    assert {"loop.fw_run", "logs._truth_row", "plant.new_work"} <= loaded, sorted(loaded)
