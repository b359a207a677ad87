"""Protobuf schema of the numeric records in a formcli run log.

The message types are built at import time from a ``FileDescriptorProto`` (file
``formcli/records.proto``, proto package ``formcli``), so no ``protoc`` step is needed. The
writer stores the full descriptor set of every schema in the MCAP file, so readers (Foxglove,
``formcli.log.reader``) decode the log from the file alone.

Topics and field paths are what Foxglove's Plot panel shows, e.g.
``/robots/follower1/state.tau_r`` or ``/robots/leader/solver.solve_time_ms``.

``formcli.RobotStep`` (topic ``/robots/<name>/state``), one per robot and control step:

==================== ======== =========================================================
field                type     meaning (unit)
==================== ======== =========================================================
step                 uint64   control step index k, from 0 (-)
time                 double   simulation time k * dt (s)
x                    double   position x in the world frame at the start of the step (m)
y                    double   position y in the world frame at the start of the step (m)
psi                  double   heading, counter-clockwise from world x (rad)
u                    double   forward speed (m/s)
omega                double   yaw rate (rad/s)
tau_r                double   right wheel torque applied during the step (N·m)
tau_l                double   left wheel torque applied during the step (N·m)
ref_x                double   reference position x the robot tracks (m)
ref_y                double   reference position y the robot tracks (m)
ref_psi              double   reference heading (rad)
distance             double   actual distance to its leader (m); NaN for the root leader
desired_distance     double   desired distance to its leader (m); NaN for the root leader
distance_error       double   distance - desired_distance (m); NaN for the root leader
angle_deg            double   actual formation angle to its leader (deg); NaN for root
desired_angle_deg    double   desired formation angle (deg); NaN for the root leader
angle_error_deg      double   angle - desired angle wrapped to (-180, 180] (deg); NaN for root
tracking_error       double   distance from (x, y) to (ref_x, ref_y) (m); for a follower its
                              formation position error, for the root leader its path error
==================== ======== =========================================================

``formcli.SolverStep`` (topic ``/robots/<name>/solver``), the report of the robot's QP:

==================== ======== =========================================================
field                type     meaning (unit)
==================== ======== =========================================================
step                 uint64   control step index k, from 0 (-)
status               string   solver status text, solver specific (e.g. "solved")
converged            bool     whether the solver reports convergence (-)
iterations           uint64   iterations used (-)
residual             double   final residual reported by the solver (solver units)
solve_time_ms        double   wall-clock solve time (ms); the only non-deterministic field
policy               string   failure policy used at this step: "" (none), "hold",
                              "fallback:NAME" or "abort"
speed_slack_mps      double   slack of the QP's speed-limit rows: how far its plan exceeds
                              the robot's speed limits (m/s); 0 when kept (formcli.model.avoidance)
turn_slack_radps     double   the same for the turn-rate limit (rad/s)
robots_slack_m       double   how far its plan comes closer to a neighbour than the bodies'
                              radii plus safety.margin_m (m); 0 when kept
obstacles_slack_m    double   the same for the obstacles (m)
==================== ======== =========================================================

``formcli.FleetStep`` (topic ``/fleet``, the ``log: {layout: fleet}`` layout of
``docs/FLEETS.md``), one per control step, every robot at once: ``step`` (uint64) and ``time``
(double) as above, then every other field of ``RobotStep`` and ``SolverStep`` as a repeated
field, entry ``i`` of each the robot ``robots[i]`` of the ``formcli.run`` metadata (the
scenario's file order), with the same names, types and units (``status`` and ``policy``
repeated strings, ``converged`` repeated bools, ``iterations`` repeated uint64s). Its schema
is a file of its own (``formcli/fleet.proto``), so the per-robot layout's schema is
unchanged.

Fields are only ever appended (numbers 1, 2, ... in the order of the tables), so a reader
of a newer log still decodes an older one: a field the older log lacks reads as its default.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PROTO_FILE = "formcli/records.proto"
PROTO_PACKAGE = "formcli"

_F = descriptor_pb2.FieldDescriptorProto
_DOUBLE = _F.TYPE_DOUBLE
_UINT64 = _F.TYPE_UINT64
_STRING = _F.TYPE_STRING
_BOOL = _F.TYPE_BOOL

ROBOT_STEP_FIELDS: tuple[tuple[str, int], ...] = (
    ("step", _UINT64),
    ("time", _DOUBLE),
    ("x", _DOUBLE),
    ("y", _DOUBLE),
    ("psi", _DOUBLE),
    ("u", _DOUBLE),
    ("omega", _DOUBLE),
    ("tau_r", _DOUBLE),
    ("tau_l", _DOUBLE),
    ("ref_x", _DOUBLE),
    ("ref_y", _DOUBLE),
    ("ref_psi", _DOUBLE),
    ("distance", _DOUBLE),
    ("desired_distance", _DOUBLE),
    ("distance_error", _DOUBLE),
    ("angle_deg", _DOUBLE),
    ("desired_angle_deg", _DOUBLE),
    ("angle_error_deg", _DOUBLE),
    ("tracking_error", _DOUBLE),
)
"""Fields of ``formcli.RobotStep`` as (name, protobuf type), numbered 1, 2, ... in order."""

SOLVER_STEP_FIELDS: tuple[tuple[str, int], ...] = (
    ("step", _UINT64),
    ("status", _STRING),
    ("converged", _BOOL),
    ("iterations", _UINT64),
    ("residual", _DOUBLE),
    ("solve_time_ms", _DOUBLE),
    ("policy", _STRING),
    ("speed_slack_mps", _DOUBLE),
    ("turn_slack_radps", _DOUBLE),
    ("robots_slack_m", _DOUBLE),
    ("obstacles_slack_m", _DOUBLE),
)
"""Fields of ``formcli.SolverStep`` as (name, protobuf type), numbered 1, 2, ... in order."""


FLEET_PROTO_FILE = "formcli/fleet.proto"

FLEET_STEP_FIELDS: tuple[tuple[str, int], ...] = (
    ("step", _UINT64),
    ("time", _DOUBLE),
    *(f for f in ROBOT_STEP_FIELDS if f[0] not in ("step", "time")),
    *(f for f in SOLVER_STEP_FIELDS if f[0] != "step"),
)
"""Fields of ``formcli.FleetStep``: every one but ``step`` and ``time`` repeated (one entry
per robot)."""


def _message(
    name: str, fields: tuple[tuple[str, int], ...], repeated: tuple[str, ...] = ()
) -> descriptor_pb2.DescriptorProto:
    msg = descriptor_pb2.DescriptorProto(name=name)
    for number, (field_name, field_type) in enumerate(fields, start=1):
        label = _F.LABEL_REPEATED if field_name in repeated else _F.LABEL_OPTIONAL
        msg.field.add(name=field_name, number=number, type=field_type, label=label)
    return msg


def build_file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """Build the ``formcli/records.proto`` file descriptor.

    Returns
    -------
    descriptor_pb2.FileDescriptorProto
        proto3 file in package ``formcli`` with messages ``RobotStep`` and ``SolverStep``.
    """
    fd = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PROTO_PACKAGE, syntax="proto3")
    fd.message_type.append(_message("RobotStep", ROBOT_STEP_FIELDS))
    fd.message_type.append(_message("SolverStep", SOLVER_STEP_FIELDS))
    return fd


def build_fleet_file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """Build the ``formcli/fleet.proto`` file descriptor: message ``FleetStep``."""
    fd = descriptor_pb2.FileDescriptorProto(
        name=FLEET_PROTO_FILE, package=PROTO_PACKAGE, syntax="proto3"
    )
    repeated = tuple(name for name, _ in FLEET_STEP_FIELDS[2:])
    fd.message_type.append(_message("FleetStep", FLEET_STEP_FIELDS, repeated))
    return fd


# A private pool keeps these types from clashing with anything in the default pool.
_POOL = descriptor_pool.DescriptorPool()
_FILE = _POOL.Add(build_file_descriptor())
_FLEET_FILE = _POOL.Add(build_fleet_file_descriptor())

RobotStep = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("formcli.RobotStep"))
"""Message class ``formcli.RobotStep`` (see the module docstring for fields)."""

SolverStep = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("formcli.SolverStep"))
"""Message class ``formcli.SolverStep`` (see the module docstring for fields)."""

FleetStep = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("formcli.FleetStep"))
"""Message class ``formcli.FleetStep`` (see the module docstring)."""

__all__ = [
    "FLEET_PROTO_FILE",
    "FLEET_STEP_FIELDS",
    "FleetStep",
    "build_fleet_file_descriptor",
    "PROTO_FILE",
    "PROTO_PACKAGE",
    "ROBOT_STEP_FIELDS",
    "SOLVER_STEP_FIELDS",
    "RobotStep",
    "SolverStep",
    "build_file_descriptor",
]
