"""The sar-v0 replay (pytest_marl_scenarios.sar.replay): Foxglove messages that show the episodes that were scored.

- through a real CaseLogWriter: per-episode grid/scene/step topics with schemas foxglove.Grid, foxglove.SceneUpdate
  and pytest_marl.ReplayStep, one frame per step of each episode, log times at start_ns + t * FRAME_NS that match the
  messages' timestamp fields, and Grid data that decodes to one byte per cell;
- the Foxglove topics register foxglove-sdk's own definitions of foxglove.Grid and foxglove.SceneUpdate (field names
  as in the protobuf descriptors the SDK ships), and every message written validates against its schema (jsonschema,
  closed to unknown fields), which a misspelled field, an unknown one or a wrong type fails;
- the grid's coverage values equal an independent computation from the agents' positions and footprints;
- positions, targets and verified flags equal an independent run of the batched env with the same policy and seed;
- episode lengths, summed rewards and successes equal pytest_marl.evaluation.evaluate for the same seed;
- the same seed gives identical messages, another seed other ones; a found episode ends with every target green.
"""

from __future__ import annotations

import base64
import json

import pytest
import torch
from foxglove.messages import Grid, SceneUpdate
from google.protobuf import descriptor_pb2
from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from pytest_marl_algorithms import RANDOM, SWEEP
from pytest_marl_scenarios.sar import SAR_V0
from pytest_marl_scenarios.sar.params import SARParams, footprint_offsets
from pytest_marl_scenarios.sar.replay import FRAME_NS, VERIFIED_COLOR, foxglove_json_schema, record_replay

from pytest_marl.api import Scenario
from pytest_marl.evaluation import evaluate
from pytest_marl.logs import CaseLogWriter, read_log
from pytest_marl.spec import resolve

START_NS = 1_700_000_000_123_456_789
SMALL = {"grid_width": 8, "grid_height": 8, "episode_length": 30}
TEAMS = {
    "grid_width": 9,
    "grid_height": 7,
    "n_lr": 2,
    "n_hr": 2,
    "n_targets": 2,
    "episode_length": 40,
    "lr_start": [(0, 0), (8, 6)],
    "lr_footprint": (3, 2),
    "hr_footprint": (1, 2),
}
SCENARIOS = pytest.mark.parametrize("params", [{}, SMALL, TEAMS], ids=["paper", "small", "teams"])
POLICIES = pytest.mark.parametrize("algorithm", [RANDOM, SWEEP], ids=["random", "sweep"])


def policy_of(algorithm, scenario, seed=0):
    return algorithm.load()(scenario, {}, seed).policy()


def record(scenario, algorithm, episodes=3, seed=5, start_ns=START_NS):
    """(frames returned, [(topic, message, time_ns, schema)]) with every message round-tripped through JSON."""
    written = []

    def write(topic, message, time_ns, schema):
        written.append((topic, json.loads(json.dumps(message)), time_ns, schema))

    frames = record_replay(scenario, policy_of(algorithm, scenario), episodes, seed, write, start_ns)
    return frames, written


def steps_of(written, episode):
    return [m for topic, m, _, _ in written if topic == f"/replay/episode_{episode}/step"]


def messages_of(written, episode, kind):
    return [m for topic, m, _, _ in written if topic == f"/replay/episode_{episode}/{kind}"]


def test_spec_names_record_replay():
    assert resolve(SAR_V0.replay, what="sar-v0 replay") is record_replay


def test_log_topics_schemas_and_frames(tmp_path):
    scenario = Scenario(SAR_V0, SMALL)
    episodes, seed = 3, 11
    path = tmp_path / "case.mcap"
    with CaseLogWriter(path) as writer:
        frames = record_replay(scenario, policy_of(SWEEP, scenario), episodes, seed, writer.write, START_NS)
    lengths = evaluate(policy_of(SWEEP, scenario), scenario, episodes, seed).lengths
    assert frames == sum(lengths)

    log = read_log(path)
    expected = {f"/replay/episode_{e}/{kind}" for e in range(episodes) for kind in ("grid", "scene", "step")}
    assert expected <= set(log.messages)
    schemas, log_times = {}, {}
    with open(path, "rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages(log_time_order=True):
            schemas[channel.topic] = schema
            log_times.setdefault(channel.topic, []).append(message.log_time)
    for e in range(episodes):
        topic = f"/replay/episode_{e}"
        assert schemas[f"{topic}/grid"].name == "foxglove.Grid"
        assert schemas[f"{topic}/scene"].name == "foxglove.SceneUpdate"
        assert schemas[f"{topic}/step"].name == "pytest_marl.ReplayStep"
        for kind, official in OFFICIAL.items():
            assert schemas[f"{topic}/{kind}"].encoding == "jsonschema"
            assert json.loads(schemas[f"{topic}/{kind}"].data) == foxglove_json_schema(official)
        steps = log.topic(f"{topic}/step")
        grids = log.topic(f"{topic}/grid")
        scenes = log.topic(f"{topic}/scene")
        assert len(steps) == len(grids) == len(scenes) == lengths[e]
        assert [s["step"] for s in steps] == list(range(1, lengths[e] + 1))
        assert [s["done"] for s in steps] == [False] * (lengths[e] - 1) + [True]
        expected_times = [START_NS + s["step"] * FRAME_NS for s in steps]
        for kind in ("grid", "scene", "step"):
            assert log_times[f"{topic}/{kind}"] == expected_times
        for grid, scene, time_ns in zip(grids, scenes, expected_times):
            stamp = {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}
            assert grid["timestamp"] == stamp
            assert all(entity["timestamp"] == stamp for entity in scene["entities"])
            assert grid["frame_id"] == "map" and grid["column_count"] == SMALL["grid_width"]
            assert grid["pose"] == {
                "position": {"x": 0.0, "y": 0.0, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            }
            assert grid["cell_size"] == {"x": 1.0, "y": 1.0}
            assert grid["row_stride"] == grid["column_count"] * grid["cell_stride"]
            assert grid["fields"] == [{"name": "coverage", "offset": 0, "type": 1}]
            data = base64.b64decode(grid["data"], validate=True)
            assert len(data) == SMALL["grid_width"] * SMALL["grid_height"] * grid["cell_stride"]
            assert set(data) <= {0, 1, 2, 3}


OFFICIAL = {"grid": Grid, "scene": SceneUpdate}
"""The foxglove-sdk message class whose official schema each replay topic (by its last path segment) must follow."""


def closed(schema):
    """``schema`` with every object closed to the properties it names: Foxglove's own schemas leave objects open, so
    without this a misspelled extra field would pass."""
    if isinstance(schema, list):
        return [closed(item) for item in schema]
    if not isinstance(schema, dict):
        return schema
    result = {key: closed(value) for key, value in schema.items()}
    if "properties" in schema:
        result["properties"] = {name: closed(value) for name, value in schema["properties"].items()}
        result.setdefault("additionalProperties", False)
    return result


def violations(schema, message):
    return [
        f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in Draft202012Validator(schema).iter_errors(message)
    ]


def descriptor_fields(message_type):
    """{official message name: its field names}, read straight from the protobuf descriptors foxglove-sdk ships."""
    fields = {}

    def collect(scope, descriptors):
        for descriptor in descriptors:
            fields[f"{scope}.{descriptor.name}"] = [field.name for field in descriptor.field]
            collect(f"{scope}.{descriptor.name}", descriptor.nested_type)

    for file in descriptor_pb2.FileDescriptorSet.FromString(message_type.get_schema().data).file:
        collect(file.package, file.message_type)
    return fields


def object_schemas(schema):
    """Every object schema inside ``schema`` (itself included)."""
    if isinstance(schema, dict):
        if "properties" in schema:
            yield schema
        for value in schema.values():
            yield from object_schemas(value)
    elif isinstance(schema, list):
        for value in schema:
            yield from object_schemas(value)


@pytest.mark.parametrize("kind", sorted(OFFICIAL))
def test_schemas_are_foxglove_sdks(kind):
    """What replay.py registers is foxglove-sdk's definition, under its official name, field for field."""
    official = OFFICIAL[kind]
    _, written = record(Scenario(SAR_V0, SMALL), SWEEP, episodes=1)
    schemas = [schema for topic, _, _, schema in written if topic.endswith(f"/{kind}")]
    assert schemas and all(schema == foxglove_json_schema(official) for schema in schemas)
    schema = schemas[0]
    Draft202012Validator.check_schema(schema)
    assert schema["title"] == official.get_schema().name == f"foxglove.{official.__name__}"
    fields = descriptor_fields(official)
    objects = list(object_schemas(schema))
    assert {o["title"] for o in objects} - {"time", "duration"} <= set(fields)
    for o in objects:
        expected = ["sec", "nsec"] if o["title"] in ("time", "duration") else fields[o["title"]]
        assert list(o["properties"]) == expected, o["title"]
        assert o.get("required", expected) == expected, o["title"]
    if kind == "grid":  # a few facts of the official foxglove.Grid JSON schema
        properties = schema["properties"]
        assert properties["data"] == {"type": "string", "contentEncoding": "base64"}
        assert properties["column_count"] == {"type": "integer", "minimum": 0}
        assert properties["timestamp"]["properties"]["nsec"] == {
            "type": "integer",
            "minimum": 0,
            "maximum": 999_999_999,
        }
        assert {"title": "UINT8", "const": 1} in properties["fields"]["items"]["properties"]["type"]["oneOf"]


@pytest.mark.parametrize("params", [SMALL, TEAMS], ids=["small", "teams"])
def test_messages_follow_the_official_schemas(params):
    """Every message written validates against its schema, closed to unknown fields: the official Foxglove schema
    for grid and scene, pytest_marl.ReplayStep for step."""
    _, written = record(Scenario(SAR_V0, params), RANDOM, episodes=2)
    kinds = set()
    for topic, message, _, schema in written:
        kind = topic.rsplit("/", 1)[1]
        kinds.add(kind)
        if kind in OFFICIAL:
            assert schema == foxglove_json_schema(OFFICIAL[kind]), topic
        else:
            assert kind == "step" and schema["title"] == "pytest_marl.ReplayStep"
            assert set(message) == set(schema["properties"]), topic
        problems = violations(closed(schema), message)
        assert not problems, f"{topic}: {problems[:5]}"
    assert kinds == {"grid", "scene", "step"}


def test_the_schema_check_catches_wrong_fields():
    """The check above is not vacuous: a misspelled field, an unknown one or a wrong type fails it."""
    _, written = record(Scenario(SAR_V0, SMALL), SWEEP, episodes=1)
    (grid, grid_schema), (scene, scene_schema) = (
        next((m, s) for topic, m, _, s in written if topic.endswith(f"/{kind}")) for kind in ("grid", "scene")
    )
    grid_schema, scene_schema = closed(grid_schema), closed(scene_schema)
    assert not violations(grid_schema, grid) and not violations(scene_schema, scene)
    renamed = {("columns" if k == "column_count" else k): v for k, v in grid.items()}
    assert violations(grid_schema, renamed)
    assert violations(grid_schema, {**grid, "cell_size": {"x": "1", "y": 1.0}})
    assert violations(grid_schema, {**grid, "fields": [{"name": "coverage", "offset": 0, "type": 99}]})
    entity = scene["entities"][0]
    assert violations(scene_schema, {**scene, "entities": [{**entity, "colour": {}}]})
    assert violations(scene_schema, {**scene, "entities": [{**entity, "frame_locked": "no"}]})
    cube = {**entity["cubes"][0], "color": {"r": 1, "g": 1, "b": 1}}
    assert violations(scene_schema, {**scene, "entities": [{**entity, "cubes": [cube]}]})


def expected_coverage(params, history):
    """0 never seen, 1 seen by a UAV_LR, 2 seen by a UAV_HR, 3 in a current footprint: computed cell by cell from
    the agents' positions so far (``history[0]`` the start cells, ``history[-1]`` the current ones)."""
    footprints = {name: footprint_offsets(params.footprint_of(a)) for a, name in enumerate(params.agent_names)}

    def sees(name, position, x, y):
        dx_low, dx_high, dy_low, dy_high = footprints[name]
        return position[0] + dx_low <= x <= position[0] + dx_high and position[1] + dy_low <= y <= position[1] + dy_high

    def ever(kind, x, y):
        return any(sees(n, p, x, y) for positions in history for n, p in positions.items() if n.startswith(kind))

    values = []
    for y in range(params.grid_height):
        for x in range(params.grid_width):
            if any(sees(n, p, x, y) for n, p in history[-1].items()):
                values.append(3)
            elif ever("hr", x, y):
                values.append(2)
            elif ever("lr", x, y):
                values.append(1)
            else:
                values.append(0)
    return bytes(values)


@pytest.mark.parametrize("params", [SMALL, TEAMS], ids=["small", "teams"])
def test_grid_coverage_matches_footprints(params):
    scenario = Scenario(SAR_V0, params)
    sar = SARParams.from_mapping(params)
    _, written = record(scenario, RANDOM, episodes=2)
    starts = {name: list(sar.start_of(a)) for a, name in enumerate(sar.agent_names)}
    for e in range(2):
        history = [starts]
        for step, grid in zip(steps_of(written, e), messages_of(written, e, "grid")):
            history.append(step["positions"])
            assert base64.b64decode(grid["data"]) == expected_coverage(sar, history), step["step"]
        assert {1, 3} <= set(base64.b64decode(grid["data"]))


def test_positions_match_an_independent_run():
    scenario = Scenario(SAR_V0, TEAMS)
    episodes, seed = 3, 21
    _, written = record(scenario, RANDOM, episodes, seed)
    # Drive the batched env by hand with a fresh policy of the same seed and read the kernel's state.
    env = scenario.make_batched_env(num_envs=episodes)
    env.set_seed(seed)
    policy = policy_of(RANDOM, scenario)
    td = env.reset()
    policy.reset(episodes)
    names = env.group_map["lr"] + env.group_map["hr"]
    seen = [[] for _ in range(episodes)]
    active = torch.ones(episodes, dtype=torch.bool)
    while active.any():
        actions = policy.act({g: td.get((g, "observation")) for g in ("lr", "hr")})
        for g in ("lr", "hr"):
            td.set((g, "action"), actions[g])
        td = env.step(td).get("next")
        for e in active.nonzero().squeeze(1).tolist():
            seen[e].append(
                {
                    "positions": dict(zip(names, env.core.positions()[e].tolist())),
                    "targets": env.core.target_positions()[e].tolist(),
                    "verified": env.core.verified()[e].tolist(),
                }
            )
        active &= ~td.get("done").reshape(episodes)
    for e in range(episodes):
        replayed = [{k: s[k] for k in ("positions", "targets", "verified")} for s in steps_of(written, e)]
        assert replayed == seen[e]
        assert set(replayed[0]["positions"]) == {"lr_0", "lr_1", "hr_0", "hr_1"}
    # Each agent moves at most one cell per step, and stays on the grid.
    for e in range(episodes):
        steps = steps_of(written, e)
        for before, after in zip(steps, steps[1:]):
            for name, (x, y) in after["positions"].items():
                bx, by = before["positions"][name]
                assert abs(x - bx) + abs(y - by) <= 1
                assert 0 <= x < TEAMS["grid_width"] and 0 <= y < TEAMS["grid_height"]


@SCENARIOS
@POLICIES
def test_replay_shows_the_evaluated_episodes(params, algorithm):
    scenario = Scenario(SAR_V0, params)
    episodes, seed = 3, 7
    frames, written = record(scenario, algorithm, episodes, seed)
    result = evaluate(policy_of(algorithm, scenario), scenario, episodes, seed)
    lengths = [len(steps_of(written, e)) for e in range(episodes)]
    assert lengths == result.lengths
    assert frames == sum(result.lengths)
    for e in range(episodes):
        steps = steps_of(written, e)
        assert sum(s["reward"] for s in steps) == pytest.approx(result.rewards[e], abs=1e-9)
        assert steps[-1]["total_reward"] == pytest.approx(result.rewards[e], abs=1e-9)
        assert steps[-1]["found"] == result.successes[e] == all(steps[-1]["verified"])


class GlobalRngPolicy:
    """Samples its moves from torch's global generator, as a stochastic learner's policy does."""

    def reset(self, num_envs):
        pass

    def act(self, observations):
        return {group: torch.randint(0, 4, obs.shape[:2]) for group, obs in observations.items()}


def test_a_stochastic_policy_replays_the_evaluated_episodes():
    scenario = Scenario(SAR_V0, SMALL)
    written = []
    torch.manual_seed(123)  # whatever the caller's generator holds, both runs seed it from the episodes' seed
    record_replay(scenario, GlobalRngPolicy(), 4, 11, lambda *message: written.append(message), START_NS)
    torch.manual_seed(456)
    result = evaluate(GlobalRngPolicy(), scenario, 4, 11)
    lengths = [len([m for topic, *m in written if topic == f"/replay/episode_{e}/step"]) for e in range(4)]
    assert lengths == result.lengths
    rewards = [sum(m["reward"] for topic, m, *_ in written if topic == f"/replay/episode_{e}/step") for e in range(4)]
    assert rewards == pytest.approx(result.rewards)


def test_same_seed_same_messages():
    scenario = Scenario(SAR_V0, SMALL)
    first = record(scenario, RANDOM, seed=3)
    assert record(scenario, RANDOM, seed=3) == first
    assert record(scenario, RANDOM, seed=4) != first
    shifted = record(scenario, RANDOM, seed=3, start_ns=0)[1]
    assert [t for _, _, t, _ in shifted] == [t - START_NS for _, _, t, _ in first[1]]


def test_found_episode_ends_green():
    scenario = Scenario(SAR_V0, TEAMS)
    _, written = record(scenario, SWEEP, episodes=3, seed=2)
    found = [e for e in range(3) if steps_of(written, e)[-1]["found"]]
    assert found, "the sweep policy should find the targets of at least one episode on a 9x7 grid"
    for e in found:
        last_step = steps_of(written, e)[-1]
        assert last_step["done"] and all(last_step["verified"])
        scenes = messages_of(written, e, "scene")
        spheres = [ent for ent in scenes[-1]["entities"] if ent["id"].startswith("target_")]
        assert len(spheres) == TEAMS["n_targets"]
        assert all(ent["spheres"][0]["color"] == VERIFIED_COLOR for ent in spheres)
        first = [ent for ent in scenes[0]["entities"] if ent["id"].startswith("target_")]
        unverified = [ent for ent, v in zip(first, steps_of(written, e)[0]["verified"]) if not v]
        assert unverified and all(ent["spheres"][0]["color"] != VERIFIED_COLOR for ent in unverified)
        (status,) = [ent for ent in scenes[-1]["entities"] if ent["id"] == "status"]
        assert "found" in status["texts"][0]["text"]
        # Where a target was verified, the grid shows a cell a UAV_HR has looked at (or looks at now).
        data = base64.b64decode(messages_of(written, e, "grid")[-1]["data"])
        for x, y in last_step["targets"]:
            assert data[y * TEAMS["grid_width"] + x] in (2, 3)


def test_scene_shows_each_agent_at_its_cell():
    scenario = Scenario(SAR_V0, TEAMS)
    sar = SARParams.from_mapping(TEAMS)
    _, written = record(scenario, RANDOM, episodes=1)
    for step, scene in zip(steps_of(written, 0), messages_of(written, 0, "scene")):
        entities = {ent["id"]: ent for ent in scene["entities"]}
        assert set(entities) == {*step["positions"], "target_0", "target_1", "status"}
        assert all(ent["frame_id"] == "map" for ent in entities.values())
        for name, (x, y) in step["positions"].items():
            body, footprint = entities[name]["cubes"]
            assert (body["pose"]["position"]["x"], body["pose"]["position"]["y"]) == (x + 0.5, y + 0.5)
            assert body["pose"]["position"]["z"] > 0
            assert footprint["color"]["a"] < 1
            # The footprint (clipped at the border, as the env clips views) is outlined and filled.
            dx_low, dx_high, dy_low, dy_high = footprint_offsets(sar.footprint_of(sar.agent_names.index(name)))
            x0, x1 = max(0, x + dx_low), min(sar.grid_width, x + dx_high + 1)
            y0, y1 = max(0, y + dy_low), min(sar.grid_height, y + dy_high + 1)
            corners = {(p["x"], p["y"]) for p in entities[name]["lines"][0]["points"]}
            assert corners == {(x0, y0), (x1, y0), (x1, y1), (x0, y1)}
            assert (footprint["size"]["x"], footprint["size"]["y"]) == (x1 - x0, y1 - y0)
            assert footprint["pose"]["position"]["x"] == (x0 + x1) / 2
        lr, hr = entities["lr_0"]["cubes"][0]["color"], entities["hr_0"]["cubes"][0]["color"]
        assert lr != hr
        for k, (x, y) in enumerate(step["targets"]):
            position = entities[f"target_{k}"]["spheres"][0]["pose"]["position"]
            assert (position["x"], position["y"]) == (x + 0.5, y + 0.5)
        assert f"step {step['step']}/" in entities["status"]["texts"][0]["text"]


def test_rejects_zero_episodes():
    scenario = Scenario(SAR_V0, SMALL)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        record_replay(scenario, policy_of(RANDOM, scenario), 0, 0, lambda *a: None, 0)
