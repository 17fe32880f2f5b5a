"""How run_episode's per-tick signals map onto schema messages, both ways (docs/recordings.md).

One table serves `EpisodeResult.save` (signals -> messages) and the reader (messages ->
signals), so a recording written by the recorder node and one saved by the one-process runner
read back under the same names. Signals the schema has no field for go to ``episode/<name>``.
"""

from __future__ import annotations

import numpy as np

from gss.schema import COMMAND, PLATFORM, SENSORS, STABILIZER, TRUTH

_INTEGER = ("active", "level", "stance")  # stabilizer fields that are small integers

# signal name -> (message key, field, dtype of the signal)
SIGNAL_FIELDS: dict[str, tuple[str, str, type]] = {
    "joint_pos": (SENSORS.key, "joint_pos", np.float64),
    "gyro": (SENSORS.key, "gyro", np.float64),
    "accel": (SENSORS.key, "accel", np.float64),
    "com": (TRUTH.key, "com", np.float64),
    "zmp": (TRUTH.key, "zmp", np.float64),
    "flip": (TRUTH.key, "flip", np.float64),
    "failed": (TRUTH.key, "failed", np.bool_),
    "base_pos": (TRUTH.key, "base_pos", np.float64),
    "base_quat": (TRUTH.key, "base_quat", np.float64),
    "command_pos": (COMMAND.key, "joint_pos", np.float64),
    "command_vel": (COMMAND.key, "joint_vel", np.float64),
    "command_stance": (COMMAND.key, "stance", np.int8),
    "platform_pose": (PLATFORM.key, "pose", np.float64),
    "platform_vel": (PLATFORM.key, "vel", np.float64),
    "platform_acc": (PLATFORM.key, "acc", np.float64),
    "impact": (PLATFORM.key, "impact", np.int8),
    "push": (PLATFORM.key, "push", np.float64),
    # Every gss/stabilizer field is the run_episode signal of the same name (x, active, q, ...).
    **{f: (STABILIZER.key, f, np.int8 if f in _INTEGER else np.float64) for f in STABILIZER.slices},
}
FT = "ft"  # (n, 2, 6): the sole wrenches, ft_left and ft_right of robot/sensors
FT_FIELDS = ("ft_left", "ft_right")
TIME = "t"  # the sensors' header time


def schema_blocks(
    signals: dict[str, np.ndarray],
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray]]:
    """Split run_episode signals into {key: {field: (n, size)}} and the rest (``episode/``)."""
    n = len(signals[TIME])
    blocks: dict[str, dict[str, np.ndarray]] = {}
    rest = {}
    for name, values in signals.items():
        if name == TIME:
            continue
        values = np.asarray(values)
        if name == FT:
            sensors = blocks.setdefault(SENSORS.key, {})
            for i, f in enumerate(FT_FIELDS):
                sensors[f] = values[:, i].astype(np.float64)
        elif name in SIGNAL_FIELDS:
            key, field, _ = SIGNAL_FIELDS[name]
            blocks.setdefault(key, {})[field] = values.reshape(n, -1).astype(np.float64)
        else:
            rest[name] = values
    return blocks, rest
