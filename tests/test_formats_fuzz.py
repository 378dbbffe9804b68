"""Seeded random damage to good files: a loader either accepts the file or refuses it with one
`InputFileError` line, and what it accepts the next stage (validator, evaluator) can use without
an exception. No other outcome is allowed, whatever the damage."""
from __future__ import annotations

import copy
import random

import pytest

from gcbha.agents.allocation import allocation_doc_from_dict, allocation_from_dict
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.evaluate import evaluate
from gcbha.agents.validate import check_allocation
from gcbha.planner.api import plan
from gcbha.planner.planfile import plan_from_dict, plan_to_dict
from gcbha.planner.validate import validate
from gcbha.scenarios.formats import instance_from_dict, instance_to_dict
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.jsonio import InputFileError

VALUES = [None, True, 0, -1, 1, 3, 2**31, 10**30, 0.5, -0.5, 1e300, 1e-300, "", "x", "pickup",
          [], [0], [0, 0], [1, 1], [-1, 0], [[0, 0]], {}, {"a": 1}]


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(doc, list):
        for i, value in enumerate(doc[:3]):
            yield from _paths(value, prefix + (i,))


def damage(doc, rng: random.Random):
    doc = copy.deepcopy(doc)
    path = rng.choice([p for p in _paths(doc) if p])
    target = doc
    for key in path[:-1]:
        target = target[key]
    if isinstance(target, dict) and rng.random() < 0.2:
        del target[path[-1]]
    else:
        target[path[-1]] = copy.deepcopy(rng.choice(VALUES))
    return doc


@pytest.fixture(scope="module")
def world():
    instance = seeded_instance(2, 4, 6)
    allocation = allocate(instance, AllocConfig(algorithm="central"))
    targets = {a.id: [p.pos for p in a.route] for a in allocation.agents}
    planned = plan(instance.grid, instance.agents, targets)
    return instance, allocation.to_dict(), plan_to_dict(planned, instance)


@pytest.mark.parametrize("seed", range(4))
def test_damaged_files_are_used_or_refused_in_one_line(world, seed):
    instance, allocation, plan_doc = world
    rng = random.Random(seed)
    accepted = 0
    for _ in range(40):
        try:
            inst = instance_from_dict(damage(instance_to_dict(instance), rng))
            accepted += 1
            assert inst.agents
        except InputFileError as exc:
            assert "\n" not in str(exc)
        try:
            doc = allocation_doc_from_dict(damage(allocation, rng), "a.json", instance)
            accepted += 1
            check_allocation(instance, doc)
            if not check_allocation(instance, doc):
                evaluate(instance, allocation_from_dict(instance, doc))
        except InputFileError as exc:
            assert "\n" not in str(exc)
        try:
            p = plan_from_dict(damage(plan_doc, rng), "p.json", instance)
            accepted += 1
            validate(instance.grid, instance.agents, {a.id: a.moves for a in p.agents}, p.tick)
        except InputFileError as exc:
            assert "\n" not in str(exc)
    assert accepted  # the damage is not all fatal: the accepting paths are exercised too
