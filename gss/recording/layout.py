"""Where everything lives in a recording: timelines, entities, properties (docs/recordings.md).

A schema message key is an entity whose ``sim_time`` component holds each message's exact
float64 header time; each field is a child entity ``<key>/<field>`` of ``Scalars`` (one series
per label), so the viewer plots it and the reader gets the float64 values back bit for bit.
run_episode signals the schema lacks go under ``episode/<name>``; what only the viewer needs
(derived, recomputable) under ``world/`` (3D scene) and ``view/`` (plots).
"""

from __future__ import annotations

from pathlib import Path

APP_ID = "gss"
TICK = "tick"  # sequence timeline: the control tick
SIM_TIME = "sim_time"  # duration timeline (ns) for humans; exact times are the header component
HEADER = "header_time"  # component on the key entity: float64 message time, bit-exact
SCALARS = "Scalars:scalars"
SERIES_NAMES = "SeriesLines:names"

EPISODE = "episode"  # run_episode signals without a schema field: episode/<name>
PROPERTY = "episode"  # the per-episode properties live at /__properties/episode
PROPERTIES_ENTITY = "/__properties/episode"
SUMMARY = "summary_json"  # property component: the whole summary as JSON
SIGNAL_INFO = "signals_json"  # property component: dtype and shape of each episode/<name>

WORLD = "world"
PLATFORM = "world/platform"  # Transform3D per tick: the platform frame O_P in the world
PLATFORM_BOX = "world/platform/box"
SUPPORT = "world/platform/support"  # support polygon, platform frame
ZMP = "world/platform/zmp"  # ZMP, platform frame
COM = "world/com"
ROBOT = "world"  # the URDF loader puts the model under world/<robot name>
LINKS = "world/links"  # world/links/<link>: Transform3D tf#/world -> link frame
WORLD_FRAME = "tf#/world"

VIEW = "view"
PLATFORM_ANGLES = "view/platform_angles"
JOINT_RANGE = "view/joint_range"  # 0 at the lower limit, 1 at the upper
ACTIVE_ACTIONS = "view/active_actions"  # action index while selected, NaN otherwise
SUPPORT_2D = "view/support"  # top view of the platform plane: zone, ZMP, CoM
DERIVED_ROOTS = (WORLD, VIEW)

VIEWER_ENV = "GSS_VIEWER_URL"  # a live viewer's gRPC URL; the recorder streams there too
BLOCK_S = 1.0  # s of messages per send_columns block


def field_entity(key: str, field: str) -> str:
    return f"{key}/{field}"


def episode_file(out_dir: str | Path, seed: int) -> Path:
    """``<out>/episode_<seed>.rrd``: the one name every writer of an episode uses."""
    return Path(out_dir) / f"episode_{int(seed):06d}.rrd"


def refuse_overwrite(path: Path, overwrite: bool) -> None:
    """Stop before a run replaces an earlier recording unless the user asked for it: a rerun of
    the same seed (maybe of another controller) would otherwise lose that file without a word."""
    if path.exists() and not overwrite:
        raise ValueError(
            f"{path} already exists; pass --overwrite to replace it or choose another --out"
        )
