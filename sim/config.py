"""``fc-sim`` configuration: YAML → validated frozen dataclasses (``fc_common.schema``).

Frames in this file: positions, attitudes and the scenario state are in the **paper frame**
(x north, y west, z up; body FLU) like ``sim.plant``; only the SIM_WIND_* parameters and everything
on the MAVLink wire are NED/FRD. Home (the origin of the local frame) is at ``home`` lat/lon/alt.
"""
from __future__ import annotations

from dataclasses import dataclass

from fc_common.schema import ConfigError, load_file, load_mapping, param
from sim.autopilot import FirmwareConfig, ScenarioConfig, StartConfig
from sim.disturbances import DisturbanceConfig
from sim.plant import PlantConfig

__all__ = ["SimConfig", "LinkConfig", "StreamRates", "LockstepConfig", "LogConfig", "HomeConfig",
           "SigningConfig", "load_config", "parse_link", "ConfigError", "STREAM_MESSAGES"]

# Stream names (MAVLink message names) → message id; what SET_MESSAGE_INTERVAL can turn on.
STREAM_MESSAGES = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "SYSTEM_TIME": 2, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "ATTITUDE_TARGET": 83, "HIGHRES_IMU": 105,
    "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "ODOMETRY": 331,
}


@dataclass(frozen=True)
class StreamRates:
    """Default rate of each stream on a link, Hz (0 = off). SET_MESSAGE_INTERVAL with param2 = 0
    restores these."""

    HEARTBEAT: float = param(1.0, lo=0.0, hi=10.0, unit="Hz")
    SYS_STATUS: float = param(1.0, lo=0.0, hi=50.0, unit="Hz")
    SYSTEM_TIME: float = param(0.5, lo=0.0, hi=10.0, unit="Hz")
    ATTITUDE: float = param(10.0, lo=0.0, hi=250.0, unit="Hz")
    ATTITUDE_QUATERNION: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    LOCAL_POSITION_NED: float = param(10.0, lo=0.0, hi=250.0, unit="Hz")
    GLOBAL_POSITION_INT: float = param(5.0, lo=0.0, hi=250.0, unit="Hz")
    ATTITUDE_TARGET: float = param(2.0, lo=0.0, hi=250.0, unit="Hz")
    HIGHRES_IMU: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    HOME_POSITION: float = param(0.5, lo=0.0, hi=10.0, unit="Hz")
    EXTENDED_SYS_STATE: float = param(1.0, lo=0.0, hi=50.0, unit="Hz")
    ODOMETRY: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")


def _api_streams() -> StreamRates:
    # PX4's "onboard" link carries the state fast; ODOMETRY at 100 Hz is also the default lockstep period
    return StreamRates(ATTITUDE=0.0, LOCAL_POSITION_NED=0.0, GLOBAL_POSITION_INT=1.0, ATTITUDE_TARGET=0.0,
                       ODOMETRY=100.0)


@dataclass(frozen=True)
class LinkConfig:
    """One UDP link: the sim binds ``bind_host:bind_port`` (0 = any free port) and sends to
    ``remote_host:remote_port`` and to every peer that has written to it."""

    role: str = param(choices=("api", "gcs"), doc="api: the offboard/API link (lockstep echoes, fast state); gcs")
    remote_port: int = param(lo=1, hi=65535)
    remote_host: str = param("127.0.0.1")
    bind_host: str = param("127.0.0.1")
    bind_port: int = param(0, lo=0, hi=65535, doc="0: an ephemeral port")
    max_rate_hz: float = param(0.0, lo=0.0, hi=1000.0, unit="Hz",
                               doc="fastest stream allowed (0: 250 Hz on api, 50 Hz on gcs)")


def _default_links() -> tuple[LinkConfig, ...]:
    # PX4 SITL instance 0: onboard link 14580 → 14540, GCS link 18570 → 14550
    return (LinkConfig(role="api", remote_port=14540, bind_port=14580),
            LinkConfig(role="gcs", remote_port=14550, bind_port=18570))


@dataclass(frozen=True)
class LockstepConfig:
    timeout_s: float = param(0.25, lo=0.001, hi=60.0, unit="s",
                             doc="wall time to wait for the echo of a state before advancing anyway")
    default_period_s: float = param(0.01, lo=0.001, hi=1.0, unit="s",
                                    doc="period when the API link has requested neither ODOMETRY nor ATTITUDE_QUATERNION")
    spin_us: float = param(300.0, lo=0.0, hi=100000.0, unit="µs",
                           doc="busy-poll the API socket this long before blocking (wake-up latency; 0: off)")
    announce_hz: float = param(10.0, lo=0.5, hi=100.0, unit="Hz",
                               doc="wall rate of HEARTBEAT + state re-sends before the first echo")


@dataclass(frozen=True)
class LogConfig:
    truth_rate_hz: float = param(100.0, lo=1.0, hi=10000.0, unit="Hz",
                                 doc="truth CSV rows per sim second in real time (lockstep: one row per period)")
    tlog: bool = param(True, doc="write sim.tlog (every frame sent and received)")
    flush_interval_s: float = param(0.5, lo=0.01, hi=60.0, unit="s", doc="wall interval of log flushes")


@dataclass(frozen=True)
class HomeConfig:
    lat_deg: float = param(47.397742, lo=-90.0, hi=90.0, unit="deg", doc="home latitude (PX4 SITL default)")
    lon_deg: float = param(8.545594, lo=-180.0, hi=180.0, unit="deg", doc="home longitude")
    alt_m: float = param(488.0, lo=-500.0, hi=9000.0, unit="m", doc="home altitude AMSL")


@dataclass(frozen=True)
class SigningConfig:
    allow_unsigned: tuple[str, ...] = param(("HEARTBEAT", "RADIO_STATUS"),
                                            doc="message types accepted unsigned when a signing key is set (PX4-like)")


@dataclass(frozen=True)
class SimConfig:
    name: str = param("sim")
    system_id: int = param(1, lo=1, hi=255)
    component_id: int = param(1, lo=1, hi=255)
    plant: PlantConfig = param(default_factory=lambda: PlantConfig(model="rigid_body"))
    firmware: FirmwareConfig = param(default_factory=FirmwareConfig)
    disturbances: DisturbanceConfig = param(default_factory=DisturbanceConfig)
    start: StartConfig = param(default_factory=StartConfig)
    scenario: ScenarioConfig = param(default_factory=ScenarioConfig)
    home: HomeConfig = param(default_factory=HomeConfig)
    links: tuple[LinkConfig, ...] = param(default_factory=_default_links)
    streams_api: StreamRates = param(default_factory=_api_streams)
    streams_gcs: StreamRates = param(default_factory=StreamRates)
    lockstep: LockstepConfig = param(default_factory=LockstepConfig)
    log: LogConfig = param(default_factory=LogConfig)
    signing: SigningConfig = param(default_factory=SigningConfig)
    statustext_interval_s: float = param(1.0, lo=0.0, hi=60.0, unit="s",
                                         doc="at most one refusal STATUSTEXT per reason per this interval")

    def __post_init__(self) -> None:
        if sum(1 for ln in self.links if ln.role == "api") > 1:
            raise ValueError("at most one link may have role 'api'")


def load_config(path) -> SimConfig:
    if path is None:
        return SimConfig()
    return load_file(SimConfig, path)


def parse_link(text: str) -> LinkConfig:
    """``ROLE=HOST:PORT[,bind=HOST:PORT]`` → LinkConfig (``--link``). ROLE: api or gcs."""
    src = f"--link {text}"
    role, sep, rest = text.partition("=")
    if not sep:
        raise ConfigError(src, "", "expected ROLE=HOST:PORT[,bind=HOST:PORT], e.g. api=127.0.0.1:14540")
    parts = rest.split(",")
    data = {"role": role.strip()}
    try:
        host, port = _hostport(parts[0])
        data["remote_host"], data["remote_port"] = host, port
        for extra in parts[1:]:
            key, _, val = extra.partition("=")
            if key.strip() == "bind":
                data["bind_host"], data["bind_port"] = _hostport(val)
            elif key.strip() == "max_rate":
                data["max_rate_hz"] = float(val)
            else:
                raise ConfigError(src, key, "unknown option (known: bind, max_rate)")
    except ValueError as exc:
        raise ConfigError(src, "", str(exc)) from exc
    return load_mapping(LinkConfig, data, src)


def _hostport(s: str) -> tuple[str, int]:
    host, sep, port = s.strip().rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, got {s!r}")
    return host, int(port)
