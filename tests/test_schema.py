"""The published JSON Schemas (scenarios/schema/) are current, and they and the loaders agree:
good files pass both; bad files fail both, except the faults only a loader can see (listed)."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from jsonschema_subset import CHECKS, ANNOTATIONS, keywords, validate
from test_formats import BAD, MINIMAL

from gcbha.agents.allocation import allocation_doc_from_dict
from gcbha.main import main
from gcbha.planner.planfile import plan_from_dict
from gcbha.scenarios.formats import FormatError, instance_from_dict, instance_to_dict
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.jsonio import InputFileError
from gcbha.scenarios.schema import NAMES, schema_text, schemas

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "scenarios" / "schema"

# faults that need two fields at once or the map: the loader refuses them, a schema cannot
LOADER_ONLY = {
    "width mismatch", "height mismatch", "short grid row", "layout does not match grid",
    "invalid layout", "agent off the map", "agent on a blocked cell",
    "2x2 footprint half blocked", "pickup on a blocked cell", "duplicate agent id",
    "duplicate task id", "t_end before t_start", "speed not dividing the fastest",
}
NOT_JSON = {"NaN time", "infinite value"}  # no JSON parser hands these to a schema


@pytest.fixture(scope="module")
def schema():
    return {name: json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())
            for name in NAMES}


def test_published_schemas_are_current_and_in_the_checked_subset(schema):
    built = schemas()
    for name in NAMES:
        assert (SCHEMA_DIR / f"{name}.schema.json").read_text() == schema_text(built[name]), \
            f"run python -m gcbha.scenarios.schema to refresh {name}.schema.json"
        assert keywords(schema[name]) <= CHECKS | ANNOTATIONS
        assert schema[name]["title"] == f"gcbha.{name}/1"


def _instances(tiny_hand_instance):
    return {"minimal": MINIMAL, "hand": instance_to_dict(tiny_hand_instance),
            "generated": instance_to_dict(seeded_instance(1, 5, 8))}


def test_good_instances_pass_both(schema, tiny_hand_instance):
    for name, doc in _instances(tiny_hand_instance).items():
        assert validate(doc, schema["instance"]) == [], name
        instance_from_dict(doc)


@pytest.mark.parametrize("case", [b for b in BAD if b[0] not in NOT_JSON], ids=lambda b: b[0])
def test_bad_instances(schema, tiny_hand_instance, case):
    name, mutate, _, _ = case
    doc = copy.deepcopy(instance_to_dict(tiny_hand_instance))
    mutate(doc)
    with pytest.raises(FormatError):
        instance_from_dict(doc)
    faults = validate(doc, schema["instance"])
    if name in LOADER_ONLY:
        assert faults == [], f"{name}: the schema sees it after all, drop it from LOADER_ONLY"
    else:
        assert faults, f"{name}: the loader refuses it, the schema does not"


BOUNDS = [
    ("agent id too large", lambda d: d["agents"][0].update(id=2**31)),
    ("negative agent id", lambda d: d["agents"][0].update(id=-1)),
    ("zero capacity", lambda d: d["agents"][0].update(capacity=0)),
    ("speed too high", lambda d: d["agents"][0].update(speed=65)),
    ("request too large", lambda d: d["tasks"][0].update(request=1e10)),
    ("no agents", lambda d: d.update(agents=[])),
    ("deadline too late", lambda d: d["tasks"][0].update(t_end=1e8)),
]


@pytest.mark.parametrize("name, mutate", BOUNDS, ids=[b[0] for b in BOUNDS])
def test_bounds_in_both(schema, name, mutate):
    doc = copy.deepcopy(MINIMAL)
    mutate(doc)
    with pytest.raises(FormatError):
        instance_from_dict(doc)
    assert validate(doc, schema["instance"]), name


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("outputs")
    inst, alloc, plan, report = (str(tmp / n) for n in ("i.json", "a.json", "p.json", "r.json"))
    assert main(["instance", "--seed", "3", "--agents", "3", "--tasks", "4", "-o", inst]) == 0
    assert main(["allocate", inst, "-o", alloc, "--quiet"]) == 0
    assert main(["plan", inst, alloc, "-o", plan]) == 0
    assert main(["swarm", "--instance", inst, "--report", report, "--quiet"]) == 0
    return {k: json.loads(Path(v).read_text()) for k, v in
            (("allocation", alloc), ("plan", plan), ("report", report))}


def test_written_files_pass_their_schema(schema, outputs):
    for name, doc in outputs.items():
        assert validate(doc, schema[name]) == [], name
    allocation_doc_from_dict(outputs["allocation"])
    plan_from_dict(outputs["plan"])


def test_experiment_report_passes_the_report_schema(schema, tiny_hand_instance):
    from gcbha.agents.allocators import AllocConfig
    from gcbha.experiments.pipeline import run_once

    doc = run_once(tiny_hand_instance, AllocConfig(algorithm="central"), 10.0).report()
    assert validate(doc, schema["report"]) == []
    assert validate(doc["instance"], schema["instance"]) == []


def _first_route(doc):
    return next(a for a in doc["agents"] if a["route"])


ALLOCATION_BAD = [
    ("tasks not a list", lambda d: d["agents"][0].update(tasks="x")),
    ("NaN-free but negative eta", lambda d: _first_route(d)["route"][0].update(eta=-1)),
    ("kind unknown", lambda d: _first_route(d)["route"][0].update(kind="drop")),
    ("pos not integers", lambda d: _first_route(d)["route"][0].update(pos=[0.5, 1])),
    ("eta missing", lambda d: _first_route(d)["route"][0].pop("eta")),
    ("agent id negative", lambda d: d["agents"][0].update(id=-1)),
    ("wrong format", lambda d: d.update(format="gcbha.plan/1")),
    ("bad fingerprint", lambda d: d["made_for"].update(fingerprint="abc")),
    ("request zero", lambda d: _first_route(d)["tasks"][0].update(request=0)),
]
PLAN_BAD = [
    ("tick zero", lambda d: d.update(tick=0)),
    ("move of five", lambda d: d["agents"][0].update(moves=[[0, 1, 1, 1, 1]])),
    ("negative tick in a move", lambda d: d["agents"][0].update(moves=[[-1, 1, 1, 1, 1, 1]])),
    ("unknown field", lambda d: d.update(colour="red")),
    ("agent without moves", lambda d: d["agents"][0].pop("moves")),
    ("nodes not an integer", lambda d: d["stats"].update(nodes=1.5)),
]


@pytest.mark.parametrize("name, mutate", ALLOCATION_BAD, ids=[b[0] for b in ALLOCATION_BAD])
def test_bad_allocations_fail_both(schema, outputs, name, mutate):
    doc = copy.deepcopy(outputs["allocation"])
    mutate(doc)
    assert validate(doc, schema["allocation"]), name
    with pytest.raises(InputFileError):
        allocation_doc_from_dict(doc)


@pytest.mark.parametrize("name, mutate", PLAN_BAD, ids=[b[0] for b in PLAN_BAD])
def test_bad_plans_fail_both(schema, outputs, name, mutate):
    doc = copy.deepcopy(outputs["plan"])
    mutate(doc)
    assert validate(doc, schema["plan"]), name
    with pytest.raises(InputFileError):
        plan_from_dict(doc)


def test_the_validator_is_not_a_rubber_stamp(schema):
    assert validate({"format": "gcbha.report/1"}, schema["report"])
    assert validate([], schema["plan"]) == ["(top level): expected object"]
    with pytest.raises(ValueError, match="unsupported keywords"):
        validate(1, {"anyOf": []})


def test_the_documentation_states_the_bounds_the_program_applies():
    from gcbha.scenarios.limits import LIMITS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    assert LIMITS.describe() in doc
