"""Step-by-step replays of SAR episodes as Foxglove messages, for the case log (``ScenarioSpec.replay`` of sar-v0).

``record_replay`` plays seeded episodes side by side on the batched face, driven exactly as
``pytest_marl.evaluation.evaluate`` drives it, so the replay shows the episodes that were scored. Each episode ``e``
gets a ``foxglove.Grid`` of what has been seen (``/replay/episode_<e>/grid``), a ``foxglove.SceneUpdate`` with the
agents, their footprints, the targets and a status line (``/replay/episode_<e>/scene``), and a plain JSON
``pytest_marl.ReplayStep`` (``/replay/episode_<e>/step``) for tests and Python readers. Frame t is at
``start_ns + t * FRAME_NS``. The two Foxglove schemas are not copied here: ``foxglove_json_schema`` derives them at
call time from the official definitions that the foxglove-sdk package ships (``foxglove.messages``).
"""

from __future__ import annotations

import base64
import copy
import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import torch
from foxglove.messages import Grid, LinePrimitiveLineType, PackedElementFieldNumericType, SceneUpdate
from google.protobuf import descriptor_pb2

from pytest_marl.api import Policy, Scenario
from pytest_marl.evaluation import play

from .params import footprint_offsets

FRAME_NS = 500_000_000
"""Two frames per second: frame t of every episode is logged at ``start_ns + t * FRAME_NS``."""

NEVER_SEEN, SEEN_BY_LR, SEEN_BY_HR, IN_VIEW = 0, 1, 2, 3
"""Values of the grid's ``coverage`` field: never seen, swept by a UAV_LR, looked at by a UAV_HR, in a current
footprint. A cell a UAV_HR has looked at shows 2 even when a UAV_LR swept it too."""

UINT8 = int(PackedElementFieldNumericType.Uint8)
LINE_LOOP = int(LinePrimitiveLineType.LineLoop)
LR_COLOR = {"r": 0.2, "g": 0.45, "b": 1.0, "a": 1.0}
HR_COLOR = {"r": 1.0, "g": 0.55, "b": 0.1, "a": 1.0}
UNVERIFIED_COLOR = {"r": 0.9, "g": 0.1, "b": 0.1, "a": 1.0}
VERIFIED_COLOR = {"r": 0.1, "g": 0.8, "b": 0.2, "a": 1.0}
TEXT_COLOR = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
FOREVER = {"sec": 0, "nsec": 0}  # a zero lifetime: shown until the entity is replaced

# --------------------------------------------------------------------------------------------- JSON schemas

_FIELD = descriptor_pb2.FieldDescriptorProto
_INTEGER, _UNSIGNED = {"type": "integer"}, {"type": "integer", "minimum": 0}
_SCALARS: dict[int, dict[str, Any]] = {
    _FIELD.TYPE_DOUBLE: {"type": "number"},
    _FIELD.TYPE_FLOAT: {"type": "number"},
    _FIELD.TYPE_INT32: _INTEGER,
    _FIELD.TYPE_SINT32: _INTEGER,
    _FIELD.TYPE_SFIXED32: _INTEGER,
    _FIELD.TYPE_INT64: _INTEGER,
    _FIELD.TYPE_SINT64: _INTEGER,
    _FIELD.TYPE_SFIXED64: _INTEGER,
    _FIELD.TYPE_UINT32: _UNSIGNED,
    _FIELD.TYPE_FIXED32: _UNSIGNED,
    _FIELD.TYPE_UINT64: _UNSIGNED,
    _FIELD.TYPE_FIXED64: _UNSIGNED,
    _FIELD.TYPE_BOOL: {"type": "boolean"},
    _FIELD.TYPE_STRING: {"type": "string"},
    _FIELD.TYPE_BYTES: {"type": "string", "contentEncoding": "base64"},
}
"""Protobuf scalar types as JSON, by the rules of the generator of foxglove-sdk's own jsonschema files."""

_NSEC = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
_TIMES: dict[str, dict[str, Any]] = {
    ".google.protobuf.Timestamp": {"type": "object", "title": "time", "properties": {"sec": _UNSIGNED, "nsec": _NSEC}},
    ".google.protobuf.Duration": {
        "type": "object",
        "title": "duration",
        "properties": {"sec": _INTEGER, "nsec": _NSEC},
    },
}
"""Foxglove's JSON encoding writes protobuf's Timestamp and Duration as ``{"sec", "nsec"}`` objects."""


def foxglove_json_schema(message_type: Any) -> dict[str, Any]:
    """The official JSON schema of a foxglove-sdk message class (``foxglove.messages.Grid``, ...), titled with its
    official name (``foxglove.Grid``).

    foxglove-sdk ships its schemas as protobuf descriptors (``message_type.get_schema()``, a FileDescriptorSet) and
    not as JSON; this turns the descriptor into JSON schema as foxglove-sdk's generator does for its jsonschema files
    (every field required, nested messages titled ``foxglove.<Name>``, enums as ``oneOf`` consts, bytes as base64
    strings, times as sec/nsec). It differs from those files only in what the descriptor does not carry: no field
    descriptions, and enums titled by their protobuf names (``foxglove.LinePrimitive.Type`` for ``foxglove.LineType``).
    """
    schema = message_type.get_schema()
    if schema.encoding != "protobuf":
        raise ValueError(f"{schema.name}: expected a protobuf descriptor from foxglove-sdk, got {schema.encoding!r}")
    messages: dict[str, descriptor_pb2.DescriptorProto] = {}
    enums: dict[str, descriptor_pb2.EnumDescriptorProto] = {}

    def collect(scope: str, message_descriptors: Any, enum_descriptors: Any) -> None:
        enums.update((f"{scope}.{enum.name}", enum) for enum in enum_descriptors)
        for descriptor in message_descriptors:
            messages[f"{scope}.{descriptor.name}"] = descriptor
            collect(f"{scope}.{descriptor.name}", descriptor.nested_type, descriptor.enum_type)

    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        collect(f".{file.package}", file.message_type, file.enum_type)

    def of_message(name: str) -> dict[str, Any]:
        if name in _TIMES:
            return copy.deepcopy(_TIMES[name])
        fields = messages[name].field
        properties = {}
        for field in fields:
            if field.type == _FIELD.TYPE_MESSAGE:
                value = of_message(field.type_name)
            elif field.type == _FIELD.TYPE_ENUM:
                constants = [{"title": v.name, "const": v.number} for v in enums[field.type_name].value]
                value = {"title": field.type_name[1:], "oneOf": constants}
            else:
                value = dict(_SCALARS[field.type])
            properties[field.name] = (
                {"type": "array", "items": value} if field.label == _FIELD.LABEL_REPEATED else value
            )
        required = [field.name for field in fields if not field.proto3_optional]
        return {"title": name[1:], "type": "object", "properties": properties, "required": required}

    return of_message(f".{schema.name}")


_CELL = {"type": "array", "items": _INTEGER, "minItems": 2, "maxItems": 2}
STEP_SCHEMA: dict[str, Any] = {
    "title": "pytest_marl.ReplayStep",
    "type": "object",
    "properties": {
        "episode": _INTEGER,
        "step": _INTEGER,
        "positions": {"type": "object", "additionalProperties": _CELL},
        "targets": {"type": "array", "items": _CELL},
        "verified": {"type": "array", "items": {"type": "boolean"}},
        "reward": {"type": "number"},
        "total_reward": {"type": "number"},
        "done": {"type": "boolean"},
        "found": {"type": "boolean"},
    },
}
"""One frame as plain JSON (this project's own schema): (x, y) per agent name and per target after step ``step``,
the team reward of that step and the episode's reward so far; ``found`` is True once every target is verified."""

# --------------------------------------------------------------------------------------------- messages


def _stamp(time_ns: int) -> dict[str, int]:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


def _pose(x: float, y: float, z: float) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": IDENTITY}


def _entity(stamp: dict[str, int], entity_id: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": stamp,
        "frame_id": "map",
        "id": entity_id,
        "lifetime": FOREVER,
        "frame_locked": False,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def _grid(stamp: dict[str, int], width: int, coverage: bytes) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": "map",
        "pose": _pose(0.0, 0.0, 0.0),
        "column_count": width,
        "cell_size": {"x": 1.0, "y": 1.0},
        "row_stride": width,
        "cell_stride": 1,
        "fields": [{"name": "coverage", "offset": 0, "type": UINT8}],
        "data": base64.b64encode(coverage).decode("ascii"),
    }


# --------------------------------------------------------------------------------------------- the replay


def record_replay(
    scenario: Scenario,
    policy: Policy,
    episodes: int,
    seed: int,
    write: Callable[[str, Mapping[str, Any], int, Mapping[str, Any]], None],
    start_ns: int,
) -> int:
    """Play ``episodes`` seeded episodes with ``policy`` and ``write`` them frame by frame; returns the frames written.

    The episodes are driven by ``pytest_marl.evaluation.play``, the loop that ``evaluate(policy, scenario,
    episodes, seed)`` scores (one env per episode, all side by side), so lengths and rewards are the evaluation's.
    Frame t (t = 1 .. length) shows the state after step t; an episode with length L has L frames, the last one its
    final state.
    """
    if episodes < 1:
        raise ValueError(f"replay episodes must be >= 1 (got {episodes})")
    env = scenario.make_batched_env(num_envs=episodes, device="cpu")
    core, params = env.core, env.params
    names = [name for group in ("lr", "hr") for name in env.group_map[group]]
    width, height, n_lr, n_agents = params.grid_width, params.grid_height, params.n_lr, params.n_agents

    # Footprint rectangles (inclusive offsets) per agent, for the coverage map and the outlines.
    offsets = [footprint_offsets(params.footprint_of(a)) for a in range(n_agents)]
    low = torch.tensor([[o[0], o[2]] for o in offsets]).view(1, n_agents, 2)
    high = torch.tensor([[o[1], o[3]] for o in offsets]).view(1, n_agents, 2)
    xs = torch.arange(width).view(1, 1, 1, width)
    ys = torch.arange(height).view(1, 1, height, 1)

    def views(positions: torch.Tensor) -> torch.Tensor:
        """(N, n_agents, H, W) bool: the cells each agent sees now."""
        lo = (positions + low).view(episodes, n_agents, 2, 1, 1)
        hi = (positions + high).view(episodes, n_agents, 2, 1, 1)
        return (xs >= lo[:, :, 0]) & (xs <= hi[:, :, 0]) & (ys >= lo[:, :, 1]) & (ys <= hi[:, :, 1])

    # Every episode starts on the start cells: what the agents see there counts as seen.
    starts = torch.tensor([params.start_of(a) for a in range(n_agents)]).expand(episodes, n_agents, 2)
    start_views = views(starts)
    seen_lr = start_views[:, :n_lr].any(1)
    seen_hr = start_views[:, n_lr:].any(1)
    totals = [0.0] * episodes
    frames = 0
    grid_schema, scene_schema = foxglove_json_schema(Grid), foxglove_json_schema(SceneUpdate)
    for step in play(policy, env, seed, scenario.spec.team_reward, what=f"scenario {scenario.id!r}"):
        positions = core.positions()
        now = views(positions)
        seen_lr |= now[:, :n_lr].any(1)
        seen_hr |= now[:, n_lr:].any(1)
        coverage = torch.full((episodes, height, width), NEVER_SEEN, dtype=torch.uint8)
        coverage[seen_lr] = SEEN_BY_LR
        coverage[seen_hr] = SEEN_BY_HR
        coverage[now.any(1)] = IN_VIEW
        frame = _Frame(
            t=core.t.tolist(),
            positions=positions.tolist(),
            targets=core.target_positions().tolist(),
            verified=core.verified().tolist(),
            rewards=step.reward.double().tolist(),
            done=step.done.tolist(),
            found=core.terminated.tolist(),
        )
        for e in step.active.nonzero().squeeze(1).tolist():
            totals[e] += frame.rewards[e]
            t = frame.t[e]
            time_ns = start_ns + t * FRAME_NS
            stamp = _stamp(time_ns)
            topic = f"/replay/episode_{e}"
            write(f"{topic}/grid", _grid(stamp, width, bytes(coverage[e].view(-1).tolist())), time_ns, grid_schema)
            write(f"{topic}/scene", _scene(params, names, offsets, frame, e, totals[e], stamp), time_ns, scene_schema)
            write(
                f"{topic}/step",
                {
                    "episode": e,
                    "step": t,
                    "positions": dict(zip(names, frame.positions[e])),
                    "targets": frame.targets[e],
                    "verified": frame.verified[e],
                    "reward": frame.rewards[e],
                    "total_reward": totals[e],
                    "done": frame.done[e],
                    "found": frame.found[e],
                },
                time_ns,
                STEP_SCHEMA,
            )
            frames += 1
    return frames


@dataclasses.dataclass(frozen=True)
class _Frame:
    """One step of every env as Python lists (converted once per step, then read per env)."""

    t: list[int]
    positions: list[list[list[int]]]
    targets: list[list[list[int]]]
    verified: list[list[bool]]
    rewards: list[float]
    done: list[bool]
    found: list[bool]


def _scene(
    params: Any,
    names: list[str],
    offsets: list[tuple[int, int, int, int]],
    frame: _Frame,
    e: int,
    total: float,
    stamp: dict[str, int],
) -> dict[str, Any]:
    """The agents (LR blue, flying above HR orange) with their footprints, the targets (red, green once verified)
    and a status line."""
    width, height = params.grid_width, params.grid_height
    entities = []
    for a, (name, (x, y)) in enumerate(zip(names, frame.positions[e])):
        is_lr = a < params.n_lr
        color = LR_COLOR if is_lr else HR_COLOR
        z = 1.0 if is_lr else 0.5
        dx_low, dx_high, dy_low, dy_high = offsets[a]
        x0, x1 = max(0, x + dx_low), min(width, x + dx_high + 1)
        y0, y1 = max(0, y + dy_low), min(height, y + dy_high + 1)
        fill = {**color, "a": 0.25}
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        entity = _entity(
            stamp,
            name,
            cubes=[
                {"pose": _pose(x + 0.5, y + 0.5, z), "size": {"x": 0.6, "y": 0.6, "z": 0.3}, "color": color},
                {
                    "pose": _pose((x0 + x1) / 2, (y0 + y1) / 2, 0.03),
                    "size": {"x": x1 - x0, "y": y1 - y0, "z": 0.02},
                    "color": fill,
                },
            ],
            lines=[
                {
                    "type": LINE_LOOP,
                    "pose": _pose(0.0, 0.0, 0.05),
                    "thickness": 0.06,
                    "scale_invariant": False,
                    "points": [{"x": float(cx), "y": float(cy), "z": 0.0} for cx, cy in corners],
                    "color": color,
                    "colors": [],
                    "indices": [],
                }
            ],
        )
        entity["metadata"] = [{"key": "type", "value": "UAV_LR" if is_lr else "UAV_HR"}]
        entities.append(entity)
    for k, ((x, y), verified) in enumerate(zip(frame.targets[e], frame.verified[e])):
        sphere = {
            "pose": _pose(x + 0.5, y + 0.5, 0.3),
            "size": {"x": 0.6, "y": 0.6, "z": 0.6},
            "color": VERIFIED_COLOR if verified else UNVERIFIED_COLOR,
        }
        entity = _entity(stamp, f"target_{k}", spheres=[sphere])
        entity["metadata"] = [{"key": "verified", "value": str(verified).lower()}]
        entities.append(entity)
    t, n_verified = frame.t[e], sum(frame.verified[e])
    if frame.found[e]:
        status = "found"
    elif frame.done[e]:
        status = "truncated"
    else:
        status = "searching"
    text = (
        f"episode {e}  step {t}/{params.episode_length}  reward {total:.2f}  "
        f"{status} ({n_verified}/{params.n_targets} verified)"
    )
    label = {
        "pose": _pose(width / 2, -1.0, 1.0),
        "billboard": True,
        "font_size": 16.0,
        "scale_invariant": True,
        "color": TEXT_COLOR,
        "text": text,
    }
    entities.append(_entity(stamp, "status", texts=[label]))
    return {"deletions": [], "entities": entities}
