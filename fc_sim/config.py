"""``fc-sim`` configuration: YAML → validated frozen dataclasses (``fc_common.schema``).

Frames in this file: positions, attitudes and the scenario state are in the **paper frame**
(x north, y west, z up; body FLU) like ``fc_sim.plant``; only the SIM_WIND_* parameters and everything
on the MAVLink wire are NED/FRD. Home (the origin of the local frame) is at ``home`` lat/lon/alt.
"""
from __future__ import annotations

from dataclasses import dataclass

from fc_common.schema import ConfigError, load_file, load_mapping, param
from fc_sim.firmware.config import FirmwareConfig, ScenarioConfig, StartConfig
from fc_sim.firmware.copter_config import CopterConfig
from fc_sim.plant import PlantConfig
from fc_sim.wind import DisturbanceConfig

__all__ = ["SimConfig", "LinkConfig", "StreamRates", "LockstepConfig", "LogConfig", "HomeConfig",
           "SigningConfig", "load_config", "parse_link", "ConfigError", "STREAM_MESSAGES", "PX4_ONBOARD_RATES_HZ"]

# Stream names (MAVLink message names) → message id; what SET_MESSAGE_INTERVAL can turn on.
STREAM_MESSAGES = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "SYSTEM_TIME": 2, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "ATTITUDE_TARGET": 83, "HIGHRES_IMU": 105,
    "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "ODOMETRY": 331,
    "ESTIMATOR_STATUS": 230, "VFR_HUD": 74, "ALTITUDE": 141, "TIMESYNC": 111, "PING": 4,
    "SCALED_PRESSURE": 29, "GPS_RAW_INT": 24, "SERVO_OUTPUT_RAW": 36, "POSITION_TARGET_LOCAL_NED": 85,
    "DISTANCE_SENSOR": 132,
}


@dataclass(frozen=True)
class StreamRates:
    """Default rate of each stream on a link, Hz of sim time (0 = off). SET_MESSAGE_INTERVAL with
    param2 = 0 restores these."""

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
    ESTIMATOR_STATUS: float = param(0.0, lo=0.0, hi=50.0, unit="Hz")
    VFR_HUD: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    ALTITUDE: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    TIMESYNC: float = param(0.0, lo=0.0, hi=50.0, unit="Hz", doc="TIMESYNC requests (tc1 = 0) to the peers")
    PING: float = param(0.0, lo=0.0, hi=10.0, unit="Hz", doc="PING requests to the peers")
    SCALED_PRESSURE: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    GPS_RAW_INT: float = param(0.0, lo=0.0, hi=50.0, unit="Hz")
    SERVO_OUTPUT_RAW: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    POSITION_TARGET_LOCAL_NED: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")
    DISTANCE_SENSOR: float = param(0.0, lo=0.0, hi=250.0, unit="Hz")


# PX4's onboard-mode defaults (the API link of PX4 SITL, ``mavlink start ... -m onboard``): the
# rates of src/modules/mavlink/mavlink_main.cpp, configure_streams_to_default(), case
# MAVLINK_MODE_ONBOARD (PX4-Autopilot main 752ecd3d1b), as measured per second of
# PX4's clock on PX4 SIH's 14540 link (docs/sitl.md). GPS_RAW_INT is "unlimited" there (every GPS
# sample: 8 Hz on SIH). Not modelled by the sim: BATTERY_STATUS (0.5 Hz), VIBRATION (0.5),
# MISSION_CURRENT (1), GPS_GLOBAL_ORIGIN (on change), OPEN_DRONE_ID_LOCATION / _SYSTEM (1),
# POSITION_TARGET_GLOBAL_INT (auto modes only).
PX4_ONBOARD_RATES_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "SYSTEM_TIME": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 50.0, "ATTITUDE_TARGET": 10.0, "HIGHRES_IMU": 50.0,
    "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 5.0, "ODOMETRY": 30.0, "ESTIMATOR_STATUS": 1.0, "VFR_HUD": 10.0,
    "ALTITUDE": 10.0, "TIMESYNC": 10.0, "PING": 1.0, "SCALED_PRESSURE": 1.0, "GPS_RAW_INT": 8.0,
    "SERVO_OUTPUT_RAW": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "DISTANCE_SENSOR": 10.0,
}


def _api_streams() -> StreamRates:
    # the API link streams like PX4's onboard link (MAVSDK and other onboard apps rely on it, they do
    # not ask); in lockstep ODOMETRY is the lockstep state every lockstep.default_period_s until the
    # client asks for a state stream, then the period follows that stream (fc_sim.mavlink.streams)
    return StreamRates(**PX4_ONBOARD_RATES_HZ)


@dataclass(frozen=True)
class LinkConfig:
    """One UDP link: the sim binds ``bind_host:bind_port`` (0 = any free port) and sends to
    ``remote_host:remote_port`` (0: nobody until a peer writes: ``udpin``) and to every peer that has
    written to it."""

    role: str = param(choices=("api", "gcs"), doc="api: the offboard/API link (lockstep echoes, fast state); gcs")
    remote_port: int = param(lo=0, hi=65535, doc="0: no initial peer (listen only, udpin)")
    remote_host: str = param("127.0.0.1")
    bind_host: str = param("127.0.0.1")
    bind_port: int = param(0, lo=0, hi=65535, doc="0: an ephemeral port")
    max_rate_hz: float = param(0.0, lo=0.0, hi=1000.0, unit="Hz",
                               doc="fastest stream allowed (0: 1000 Hz on api, as PX4's mavlink loop; 50 Hz on gcs)")

    def __post_init__(self) -> None:
        if self.remote_port == 0 and self.bind_port == 0:
            raise ValueError("a link needs a remote port (udpout) or a bind port (udpin)")


def _default_links() -> tuple[LinkConfig, ...]:
    # PX4 SITL instance 0: onboard link 14580 → 14540, GCS link 18570 → 14550
    return (LinkConfig(role="api", remote_port=14540, bind_port=14580),
            LinkConfig(role="gcs", remote_port=14550, bind_port=18570))


@dataclass(frozen=True)
class LockstepConfig:
    timeout_s: float = param(0.25, lo=0.001, hi=60.0, unit="s",
                             doc="wall time to wait for the echo of a state before advancing anyway")
    default_period_s: float = param(0.01, lo=0.001, hi=1.0, unit="s",
                                    doc="period (and ODOMETRY's interval on the API link) until the client asks for "
                                        "ODOMETRY or ATTITUDE_QUATERNION with SET_MESSAGE_INTERVAL")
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
    personality: str = param("px4", choices=("px4", "ardupilot"),
                             doc="the autopilot the sim imitates: px4 (PX4, the default) or ardupilot (ArduPilot "
                                 "Copter 4.7: docs/sim_ardupilot.md; streams_api/streams_gcs and lockstep unused)")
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
    ardupilot: CopterConfig = param(default_factory=CopterConfig)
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
    """A ``--link`` value → LinkConfig. Forms (ROLE: api or gcs):

    ``ROLE=HOST:PORT[,bind=HOST:PORT][,max_rate=HZ]``  send to HOST:PORT from a bound socket (as before)
    ``udpout:HOST:PORT[,...]``                          the same, role api (a URL alone is the API link)
    ``udpin:HOST:PORT[,...]``                           bind HOST:PORT, reply to whoever writes; role api
    ``ROLE=udpout:HOST:PORT`` / ``ROLE=udpin:HOST:PORT``  a URL with an explicit role

    The URL schemes are pymavlink's (``udpout``: we send first; ``udpin``: we listen)."""
    src = f"--link {text}"
    role, rest = "api", text.strip()
    head = rest.split(",", 1)[0]
    if not head.startswith(("udpin:", "udpout:", "udp:")):
        role, sep, rest = rest.partition("=")
        if not sep:
            raise ConfigError(src, "", "expected ROLE=HOST:PORT[,bind=HOST:PORT], udpout:HOST:PORT or "
                                       "udpin:HOST:PORT, e.g. api=127.0.0.1:14540")
        role = role.strip()
    parts = rest.split(",")
    data = {"role": role}
    try:
        first = parts[0].strip()
        scheme = "udpout"
        for sch in ("udpin:", "udpout:", "udp:"):
            if first.startswith(sch):
                scheme, first = sch[:-1], first[len(sch):]
                break
        host, port = _hostport(first)
        if scheme in ("udpin", "udp"):          # pymavlink's udp: is udpin
            data["bind_host"], data["bind_port"], data["remote_port"] = host, port, 0
        else:
            data["remote_host"], data["remote_port"] = host, port
        for extra in parts[1:]:
            key, _, val = extra.partition("=")
            if key.strip() == "bind":
                if scheme != "udpout":
                    raise ConfigError(src, "bind", "only for udpout links (udpin binds its own address)")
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
