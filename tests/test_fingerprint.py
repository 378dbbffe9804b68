"""Files that say which instance they belong to: fingerprints, generator records, mismatches."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest

from gcbha.main import main
from gcbha.scenarios.formats import (check_made_for, fingerprint, instance_to_dict,
                                     load_instance, made_for, save_instance)
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.jsonio import InputFileError


def test_fingerprint_is_the_contents_not_the_spelling(tiny_hand_instance, tmp_path):
    fp = fingerprint(tiny_hand_instance)
    assert len(fp) == 64 and int(fp, 16) >= 0
    save_instance(tiny_hand_instance, tmp_path / "a.json")
    loaded = load_instance(tmp_path / "a.json")
    assert fingerprint(loaded) == fp
    assert json.loads((tmp_path / "a.json").read_text())["fingerprint"] == fp
    # integers where the model holds floats, and a generator record, change nothing
    t0 = tiny_hand_instance.tasks[0]
    ints = replace(tiny_hand_instance, tasks=[replace(t0, t_start=0, t_end=50, request=20),
                                              *tiny_hand_instance.tasks[1:]],
                   generator={"seed": 3})
    assert fingerprint(ints) == fp
    later = replace(tiny_hand_instance, tasks=[replace(t0, t_end=51.0),
                                               *tiny_hand_instance.tasks[1:]])
    assert fingerprint(later) != fp


def test_generated_instances_record_how_they_were_made(tmp_path):
    inst = seeded_instance(3, 4, 6)
    assert inst.generator["seed"] == 3 and inst.generator["agents"] == 4
    assert inst.generator["tasks"] == 6 and inst.generator["map"] == "warehouse"
    again = seeded_instance(inst.generator["seed"], inst.generator["agents"],
                            inst.generator["tasks"])
    assert fingerprint(again) == fingerprint(inst)
    out = tmp_path / "i.json"
    assert main(["instance", "--seed", "5", "--agents", "3", "--tasks", "4", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["generator"]["seed"] == 5 and doc["generator"]["map"] == "warehouse"
    assert load_instance(out).generator == doc["generator"]


def test_a_hand_edit_is_a_new_instance_without_touching_the_fingerprint(tiny_hand_instance,
                                                                        tmp_path):
    data = instance_to_dict(tiny_hand_instance)
    data["tasks"][0]["t_end"] = 49.0
    (tmp_path / "e.json").write_text(json.dumps(data))
    edited = load_instance(tmp_path / "e.json")  # the stale stated value is not trusted
    assert fingerprint(edited) != data["fingerprint"]
    doc = {"format": "gcbha.allocation/1", "made_for": made_for(tiny_hand_instance)}
    with pytest.raises(InputFileError, match=r"^a\.json: made for instance [0-9a-f]{12}\.\.\., "
                                             r"not e\.json \([0-9a-f]{12}\.\.\.\)$"):
        check_made_for(doc, edited, "a.json", "e.json")


def test_made_for_checks(tiny_hand_instance):
    check_made_for({"format": "x"}, tiny_hand_instance, "a.json", "i.json")  # hand-made: no claim
    check_made_for({"made_for": made_for(tiny_hand_instance)}, tiny_hand_instance, "a", "i")
    for bad, field in ((5, "made_for"), ({"fingerprint": "abc"}, "made_for.fingerprint")):
        with pytest.raises(InputFileError, match=rf"^a\.json: {field}: expected"):
            check_made_for({"made_for": bad}, tiny_hand_instance, "a.json", "i.json")


def test_mismatch_names_how_the_other_instance_was_made(tiny_hand_instance):
    other = seeded_instance(1, 3, 4)
    with pytest.raises(InputFileError, match=r"generated with --seed 1 --agents 3 --tasks 4\), "
                                             "not i.json"):
        check_made_for({"made_for": made_for(other)}, tiny_hand_instance, "a.json", "i.json")


@pytest.fixture
def two_instances(tmp_path):
    for seed in (1, 2):
        assert main(["instance", "--seed", str(seed), "--agents", "3", "--tasks", "4",
                     "-o", str(tmp_path / f"i{seed}.json")]) == 0
    return tmp_path


def test_check_and_check_plan_refuse_another_instance(two_instances, capsys):
    d = two_instances
    i1, i2, alloc, plan = (str(d / n) for n in ("i1.json", "i2.json", "a.json", "p.json"))
    assert main(["allocate", i1, "--algorithm", "central", "-o", alloc, "--quiet"]) == 0
    assert json.loads(open(alloc).read())["made_for"]["fingerprint"] == \
        fingerprint(load_instance(i1))
    assert main(["check", i1, alloc]) == 0
    capsys.readouterr()
    assert main(["check", i2, alloc]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"{alloc}: made for instance ") and f", not {i2} (" in err
    assert len(err.splitlines()) == 1 and "--seed 1" in err

    assert main(["plan", i1, alloc, "-o", plan]) == 0
    assert json.loads(open(plan).read())["made_for"]["fingerprint"] == \
        fingerprint(load_instance(i1))
    assert main(["check-plan", i1, plan]) == 0
    capsys.readouterr()
    assert main(["check-plan", i2, plan]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{plan}: made for instance " in err and len(err.splitlines()) == 1
    assert main(["plan", i2, alloc, "-o", str(d / "p2.json")]) == 2
    assert f"{alloc}: made for instance " in capsys.readouterr().err


def test_show_prints_the_fingerprint(two_instances, capsys):
    path = two_instances / "i1.json"
    capsys.readouterr()
    assert main(["show", str(path), "--no-map"]) == 0
    out = capsys.readouterr().out
    assert fingerprint(load_instance(path))[:12] in out and "--seed 1" in out



def test_canonical_json_is_the_documented_text():
    """So that another tool can compute the same fingerprint from docs/formats.md alone."""
    import hashlib

    from gcbha.scenarios.formats import instance_from_dict
    from gcbha.scenarios.jsonio import canonical_json

    assert canonical_json({"b": [1.0, 0.5, "é"], "a": {"z": None, "y": True}}) == \
        '{"a":{"y":true,"z":null},"b":[1,0.5,"\\u00e9"]}'
    minimal = {"map": {"grid": ["..", ".."]}, "agents": [{"id": 0, "pos": [0, 0]}], "tasks": []}
    contents = {"agents": [{"capacity": 100, "cargo": ["general"], "id": 0, "pos": [0, 0],
                            "size": 1, "speed": 1}],
                "map": {"grid": ["..", ".."], "height": 2, "width": 2},
                "params": {"capacity": True, "lambda": 0.1, "request_group": 50}, "tasks": []}
    text = json.dumps(contents, sort_keys=True, separators=(",", ":"))
    assert fingerprint(instance_from_dict(minimal)) == hashlib.sha256(text.encode()).hexdigest()
