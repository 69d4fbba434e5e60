"""The recording's message schemas, declared once in a table and built into protobuf classes.

Every stream is a *packet* message: a run of consecutive samples, each field a repeated column
holding `width` values per sample, sample-major (row-major [sample][element]). Width "M" means one
value per name of the message's names field (`accel_names` for MSS messages: one per
accelerometer, in that order; `names` for estimates: one per state element). The same table produces the
protobuf descriptors embedded in MCAP files and the `.proto` text in docs/ICD.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from ..channels import CHANNELS

PACKAGE = "streamest.v1"
FILE_NAME = "streamest/v1/telemetry.proto"


@dataclass(frozen=True)
class Field:
    """One column of a packet message."""

    name: str
    proto_type: str  # sfixed64, fixed32, sfixed32, float, double, string
    width: int | str  # values per sample: an int, "M" (per accelerometer) or "names"
    doc: str
    repeated: bool = True
    optional: bool = False  # added after the first recordings: a packet without it reads it as nan


@dataclass(frozen=True)
class MessageType:
    """A message: name, documentation and fields."""

    name: str
    doc: str
    fields: tuple[Field, ...]

    def field(self, name: str) -> Field:
        """The field called `name`."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")

    @property
    def columns(self) -> tuple[Field, ...]:
        """Fields that are per-sample numeric columns."""
        return tuple(f for f in self.fields if f.width != "names" and f.repeated)


_T_NS = Field("t_ns", "sfixed64", 1, "sample time, ns since the mission epoch (the MCAP log_time clock)")
_NAMES = Field("accel_names", "string", "names", "accelerometer names, the order of every M-wide column")

MESSAGES: dict[str, MessageType] = {m.name: m for m in (
    MessageType("MssFrames", "30 Hz MSS samples: raw accelerometer counts and gyro rates", (
        _T_NS,
        Field("counter", "fixed32", 1, "frame counter: samples since the mission epoch (t = counter / rate)"),
        Field("accel_counts", "sfixed32", "M", "raw accelerometer ADC counts (Eq. 1: a_in = counts * counts_to_m_s2)"),
        Field("gyro_rad_s", "float", 3, "gyro outputs, rad/s, along the body's gyro axes"),
        _NAMES)),
    MessageType("Housekeeping", "3 Hz housekeeping: temperatures, high pressure, bus voltage", (
        _T_NS,
        *(Field(c.name, "float", c.width, c.doc) for c in CHANNELS if not c.optional),  # channels.py
        _NAMES,
        # channels added later number after the names, so that a recording's field numbers never change
        *(Field(c.name, "float", c.width, c.doc, optional=True) for c in CHANNELS if c.optional))),
    MessageType("Event", "a discrete event: thruster firing, tank opening, MSS switch-on", (
        Field("t_ns", "sfixed64", 1, "event time, ns since the mission epoch", repeated=False),
        Field("kind", "string", 1, "thruster | tank_open | mss_on | free_flight", repeated=False),
        Field("name", "string", 1, "thruster pair (e.g. Z2-Z3) or tank name", repeated=False),
        Field("duration_s", "double", 1, "firing duration, s (thruster); window length, s (free_flight)", repeated=False),
        Field("value", "double", 1, "HPT after a tank opening, bar", repeated=False),
        Field("text", "string", 1, "free text", repeated=False))),
    MessageType("Auxiliary", "auxiliary channels a log carries beside the MSS (e.g. a flywheel's speed)", (
        _T_NS,
        Field("value", "float", "M", "channel values, one per name, in the unit the name ends with"),
        Field("names", "string", "names", "channel names (with their unit, e.g. flywheel_rad_s), the order of value"))),
    MessageType("TruthKinematics", "simulation truth at 30 Hz (scoring only)", (
        _T_NS,
        Field("rate_rad_s", "double", 3, "true body rate Omega, rad/s, tank axes"),
        Field("rate_dot_rad_s2", "double", 3, "true angular acceleration Omega', rad/s^2, tank axes"))),
    MessageType("TruthState", "simulation truth at 1 Hz (scoring only)", (
        _T_NS,
        Field("cm_m", "double", 3, "true system c.m. d_C, m, tank axes"),
        Field("attitude_wxyz", "double", 4, "body-to-inertial quaternion"),
        Field("torque_N_m", "double", 3, "external torque (constant + leak + thrusters + effects), N m, tank axes"),
        Field("damping_torque_N_m", "double", 3, "liquid nutation-damping torque, N m, tank axes"),
        Field("force_N", "double", 3, "external force (leak + thrusters), N, tank axes"),
        Field("hpt_bar", "double", 1, "true high pressure, bar"),
        Field("spin_rad_s", "double", 1, "true rate along the major principal axis e3, rad/s"),
        Field("accel_nominal_m_s2", "double", "M", "noise-free true reading a_n (Eq. 16), m/s^2"),
        Field("accel_error_m_s2", "double", "M", "in-flight error a_err: Eq. 20 + extra effects, m/s^2"),
        Field("gyro_bias_rad_s", "double", 3, "true gyro bias, rad/s"),
        _NAMES)),
)}

_EST_NAMES = Field("names", "string", "names", "element names, the order of value and sigma")
MESSAGES.update({m.name: m for m in (
    MessageType("Estimate", "EKF estimate of one state block with its 1-sigma, one sample per message", (
        _T_NS,
        Field("value", "double", "M", "estimate, in the block's unit (see spec/model_file.py)"),
        Field("sigma", "double", "M", "1-sigma uncertainty, same unit"),
        _EST_NAMES)),
    MessageType("Innovations", "EKF innovation statistics per sensor since the previous message", (
        _T_NS,
        Field("nis", "double", "M", "mean normalised innovation squared of the accepted updates (1 when consistent)"),
        Field("accepted", "double", "M", "updates accepted"),
        Field("rejected", "double", "M", "updates rejected by the gate or withheld (saturation, switch-on, manoeuvre)"),
        Field("mean", "double", "M", "mean signed innovation of the accepted updates (m/s^2 or rad/s; the residual tracer's input)"),
        _EST_NAMES)),
)})

# Topics of a recording and their message types (estimate topics: /estimate/<block>, /estimate/innovations).
TOPICS: dict[str, str] = {
    "/mss/frames": "MssFrames",
    "/mss/housekeeping": "Housekeeping",
    "/mss/events": "Event",
    "/aux/channels": "Auxiliary",
    "/truth/kinematics": "TruthKinematics",
    "/truth/state": "TruthState",
}
TELEMETRY_TOPICS = ("/mss/frames", "/mss/housekeeping", "/mss/events")
TRUTH_PREFIX = "/truth/"

_PROTO_TYPES = {
    "sfixed64": descriptor_pb2.FieldDescriptorProto.TYPE_SFIXED64,
    "fixed32": descriptor_pb2.FieldDescriptorProto.TYPE_FIXED32,
    "sfixed32": descriptor_pb2.FieldDescriptorProto.TYPE_SFIXED32,
    "float": descriptor_pb2.FieldDescriptorProto.TYPE_FLOAT,
    "double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
    "string": descriptor_pb2.FieldDescriptorProto.TYPE_STRING,
}
NUMPY_DTYPES = {"sfixed64": np.int64, "fixed32": np.uint32, "sfixed32": np.int32,
                "float": np.float32, "double": np.float64}


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The FileDescriptorProto of all messages (proto3)."""
    fdp = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    lab = descriptor_pb2.FieldDescriptorProto
    for m in MESSAGES.values():
        mt = fdp.message_type.add(name=m.name)
        for i, f in enumerate(m.fields, start=1):
            mt.field.add(name=f.name, number=i, type=_PROTO_TYPES[f.proto_type],
                         label=lab.LABEL_REPEATED if f.repeated else lab.LABEL_OPTIONAL)
    return fdp


@lru_cache(maxsize=1)
def _classes() -> dict[str, type]:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_descriptor())
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
            for name in MESSAGES}


def message_class(name: str) -> type:
    """The generated protobuf class of a message type."""
    return _classes()[name]


def descriptor_set_bytes() -> bytes:
    """Serialized FileDescriptorSet, as MCAP embeds for protobuf channels."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(file_descriptor())
    return fds.SerializeToString()


def proto_text() -> str:
    """The schemas as .proto source (for docs/ICD.md and other ground segments)."""
    lines = ['syntax = "proto3";', f"package {PACKAGE};", ""]
    for m in MESSAGES.values():
        lines.append(f"// {m.doc}")
        lines.append(f"message {m.name} {{")
        for i, f in enumerate(m.fields, start=1):
            rep = "repeated " if f.repeated else ""
            width = "" if not f.repeated or f.width == "names" else f" [{f.width} per sample]"
            lines.append(f"  {rep}{f.proto_type} {f.name} = {i};  // {f.doc}{width}")
        lines.append("}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":  # python -m streamest.telemetry.schema > telemetry.proto
    print(proto_text(), end="")
