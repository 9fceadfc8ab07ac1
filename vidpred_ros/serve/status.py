"""What the predictor says about itself on ``/diagnostics``, assembled without ROS.

One status: the camera's rates as received and as stamped, each state and action
stream's received rate, the age and sync error of the context a call would get
now, the last call's latency, and the model and device served. Its level follows
diagnostic_msgs: OK, WARN (frames lost in transport, or the last call refused),
ERROR (no context can be formed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vidpred_ros.errors import InputError
from vidpred_ros.serve.context import ContextBuffer

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels


@dataclass
class CallStats:
    """The service's calls so far, and the last one."""

    answered: int = 0
    refused: int = 0
    last_seconds: float | None = None
    last_model_seconds: float | None = None
    last_message: str = ""

    def record(self, success: bool, seconds: float, model_seconds: float, message: str) -> None:
        self.answered += success
        self.refused += not success
        self.last_seconds, self.last_model_seconds, self.last_message = seconds, model_seconds, message


@dataclass
class Status:
    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


def predictor_status(buffer: ContextBuffer, calls: CallStats, now_ns: int, max_age_ns: int,
                     served: dict[str, str]) -> Status:
    """The node's status at ``now_ns``; ``served`` names the model, device and camera subscription."""
    camera = buffer.camera_rate
    stamped = camera.stamped_hz(now_ns)
    values = dict(served)
    values["camera received Hz"] = f"{camera.received_hz(now_ns):.1f}"
    values["camera stamped Hz"] = "-" if stamped is None else f"{stamped:.1f}"
    for topic, rate in buffer.stream_rates.items():
        values[f"{topic} received Hz"] = f"{rate.received_hz(now_ns):.1f}"
    level, message = OK, "serving"
    try:
        context = buffer.context(now_ns, max_age_ns)
        values["context age s"] = f"{(now_ns - context.stamp_ns) / 1e9:.3f}"
        values["sync error ms"] = f"{context.sync_error_ms:.1f}"
        values["context"] = "ok"
    except InputError as error:
        # The message stays short (ros2 topic echo cuts long strings); the whole reason is a value.
        text = str(error)
        summary = text.split(":", 1)[0] if text.startswith(("no context", "context is")) else "no context"
        level, message = ERROR, summary
        values["context age s"] = values["sync error ms"] = "-"
        values["context"] = text
    values["calls answered"], values["calls refused"] = str(calls.answered), str(calls.refused)
    values["last call s"] = "-" if calls.last_seconds is None else f"{calls.last_seconds:.3f}"
    values["last call model s"] = "-" if calls.last_model_seconds is None else f"{calls.last_model_seconds:.3f}"
    values["last refusal"] = calls.last_message or "-"
    if level == OK and stamped is not None and camera.received_hz(now_ns) < 0.8 * stamped:
        level, message = WARN, (f"serving; camera frames lost: {camera.received_hz(now_ns):.1f} of "
                                f"{stamped:.1f} per second arrive")
    elif level == OK and calls.last_message:
        level, message = WARN, "serving; the last call was refused (see last refusal)"
    return Status(level, message, values)
