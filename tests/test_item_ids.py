"""Item ids as typed values (agents/pieces.py): each kind packs into a range of its own of
one int64, the same numbers robots have always derived, and what cannot be packed is
refused, so no two items share an id."""
from __future__ import annotations

import json
import random
from dataclasses import replace

import pytest

from gcbha.agents.pieces import (GROUP_ID_BASE, HANDED_ID_BASE, MAX_PIECES, PIECE_ID_BASE,
                                 ItemId, Kind, group_id, handed_id, pieces)
from gcbha.main import main
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.formats import instance_to_dict
from gcbha.scenarios.model import Task


def _task(j: int) -> Task:
    return Task(j, (0, 0), (1, 1), 0.0, 10.0, 1.0, value=1.0)


def test_every_kind_packs_where_its_numbers_always_were_and_back():
    rng = random.Random(3)
    for _ in range(2000):
        t, k, n = rng.randrange(PIECE_ID_BASE), rng.randrange(MAX_PIECES), rng.randrange(1, 50)
        piece = ItemId(Kind.PIECE, t, k).pack()
        assert piece == (k + 1) * PIECE_ID_BASE + t
        assert group_id([_task(piece), _task(piece + 1)]) == GROUP_ID_BASE + piece
        assert group_id([_task(t)]) == GROUP_ID_BASE + t
        again = handed_id(n * HANDED_ID_BASE + piece, piece)
        assert again == (n + 1) * HANDED_ID_BASE + piece
        assert handed_id(GROUP_ID_BASE + t, t) == HANDED_ID_BASE + t
        for value in (t, piece, GROUP_ID_BASE + piece, again):
            assert ItemId.unpack(value).pack() == value
        assert ItemId.unpack(again) == ItemId(Kind.HANDED, t, k, n + 1)


def test_what_cannot_be_packed_is_refused_not_folded_onto_another_kind():
    for bad in (ItemId(Kind.PIECE, 4, MAX_PIECES),  # (a 100th piece would be a group's id)
                ItemId(Kind.ORDER, PIECE_ID_BASE), ItemId(Kind.PIECE, -1, 0),
                ItemId(Kind.GROUP, 4, None, 2), ItemId(Kind.HANDED, 4), ItemId(Kind.ORDER, 4, 0)):
        with pytest.raises(ValueError):
            bad.pack()
    for value in (-1, 2 * GROUP_ID_BASE, HANDED_ID_BASE + GROUP_ID_BASE):
        with pytest.raises(ValueError):
            ItemId.unpack(value)


def test_an_order_of_more_pieces_than_can_be_named_is_refused_at_the_start(tmp_path, capsys):
    inst = seeded_instance(1, 4, 6)
    doc = instance_to_dict(inst)
    smallest = min(a["capacity"] for a in doc["agents"])
    doc["tasks"][0]["request"] = smallest * (MAX_PIECES + 20)
    path = tmp_path / "big.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="cannot be named"):
        pieces([replace(inst.tasks[0], request=smallest * (MAX_PIECES + 20))], inst.agents)
    assert main(["swarm", "--instance", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be named" in err[0]
