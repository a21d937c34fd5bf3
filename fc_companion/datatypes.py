"""Value types that flow through a control tick (frozen, slotted, plain floats).

All quantities are in the **paper frame** (world NWU, z up; body FLU; see ``fc_common.frames``)
and SI units. Channel order for six-channel tuples is always ``CHANNELS``: x, y, z, φ, θ, ψ.
"""
from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

CHANNELS: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi")
TRANSLATIONAL = ("x", "y", "z")
ROTATIONAL = ("phi", "theta", "psi")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Measured vehicle state at ``t_s`` (controller time base, seconds)."""

    t_s: float
    pos_m: Vec3                 # x, y, z (z up)
    vel_m_s: Vec3               # world-frame velocity
    euler_rad: Vec3             # roll φ, pitch θ, yaw ψ (ZYX)
    body_rate_rad_s: Vec3       # p, q, r about body FLU axes


@dataclass(frozen=True, slots=True)
class Reference:
    """Desired trajectory at ``t_s``."""

    t_s: float
    pos_m: Vec3
    vel_m_s: Vec3
    acc_m_s2: Vec3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0


@dataclass(frozen=True, slots=True)
class ControlDiagnostics:
    """What the controller computed on the way to its command (one entry per channel)."""

    error: Vec6                 # actual − desired (eq. 22); φ, θ against the filtered φ_d, θ_d
    s: Vec6                     # sliding variables (eq. 17–21)
    k: Vec6                     # switching gains in use
    lam: Vec6                   # sliding slopes in use (λ_φ, λ_θ from the fuzzy system)
    u: Vec6                     # channel outputs: accelerations (m/s²), angular accelerations (rad/s²)
    mpc_status: str = "off"     # "off", "held", "solved", "failed"
    mpc_failures: int = 0
    thrust_saturated: bool = False
    tilt_saturated: bool = False
    torque_saturated: bool = False


Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Command:
    """One control output.

    ``attitude_q`` is the attitude setpoint for an autopilot's attitude loop: unit quaternion
    (w, x, y, z), body FLU → world NWU (the convention of ``fc_common.frames.euler_to_quat``), built
    from the desired thrust direction and the yaw reference as PX4's ``bodyzToAttitude`` does, so
    its body z is the commanded thrust direction whatever the current yaw (``None``: a controller
    that has none; then the Euler angles are the setpoint). ``attitude_rad`` is its ZYX Euler
    angles (φ_d, θ_d, ψ_d), kept for logs and plots."""

    t_s: float
    thrust_n: float
    attitude_rad: Vec3
    body_rate_rad_s: Vec3       # rate-level command (p, q, r), FLU
    torque_nm: Vec3             # τ = J·u (eq. 8 with B = I)
    ang_acc_rad_s2: Vec3        # u_φ, u_θ, u_ψ
    diag: ControlDiagnostics | None = field(default=None, compare=False)
    attitude_q: Quat | None = None


# ---------------------------------------------------------------- fast construction
# A frozen dataclass's __init__ sets each field through object.__setattr__ (a name lookup and the
# frozen check per field): ~2 µs per object, and a tick builds four (the state, the reference, the
# diagnostics, the command). These constructors build the same objects (equal, same repr, frozen
# afterwards) through the slots' own descriptors, positionally and with every field given; the
# code is generated per class as dataclasses generates its __init__.

def fast_constructor(cls):
    """``make(*every field in order) -> cls`` for a frozen, slotted dataclass ``cls``."""
    names = tuple(cls.__dataclass_fields__)
    ns = {"_new": object.__new__, "_cls": cls}
    ns.update({f"_set_{n}": cls.__dict__[n].__set__ for n in names})
    body = "\n".join(f"    _set_{n}(o, {n})" for n in names)
    exec(f"def make({', '.join(names)}):\n    o = _new(_cls)\n{body}\n    return o\n", ns)
    make = ns["make"]
    make.__name__ = make.__qualname__ = f"make_{cls.__name__}"
    make.__doc__ = f"``{cls.__name__}(...)`` with every field given, built in a fraction of its __init__'s time."
    return make


make_state = fast_constructor(VehicleState)
make_reference = fast_constructor(Reference)
make_diagnostics = fast_constructor(ControlDiagnostics)
make_command = fast_constructor(Command)
