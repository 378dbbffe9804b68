"""The fault model: parsing with one-line errors, seeded decisions, partitions, the radio."""

from __future__ import annotations

import numpy as np
import pytest

from gcbha.transport.base import TransportStats
from gcbha.transport.faults import Delay, FaultConfigError, FaultModel, LinkFaults
from gcbha.transport.radio import Radio


def test_from_dict_full():
    f = FaultModel.from_dict({
        "loss": 0.3, "delay_ms": [20, 200], "duplicate": 0.1, "reorder": 0.2,
        "reorder_delay": {"dist": "exponential", "mean": 0.1}, "radio": "range:12",
        "requests": True,
        "partitions": [{"start": 5, "end": 15.5, "groups": [[0, 1], ["2", 3]]}],
    })
    assert f.loss == 0.3 and f.delay == Delay("uniform", 0.02, 0.2)
    assert f.reorder_delay == Delay("exponential", 0.1) and f.radio == Radio(12.0) and f.requests
    assert f.partitions[0].groups == (frozenset({"0", "1"}), frozenset({"2", "3"}))
    assert FaultModel.from_dict({}).is_clean and FaultModel.from_dict(None).is_clean
    assert FaultModel.from_dict({"delay": 0.05}).delay == Delay("fixed", 0.05)
    assert FaultModel.from_dict({"delay": {"dist": "normal", "mean": 0.1, "std": 0.02}}).delay \
        == Delay("normal", 0.1, 0.02)
    assert FaultModel.from_dict({"delay_ms": {"dist": "lognormal", "median": 50, "sigma": 0.5}}
                                ).delay == Delay("lognormal", 0.05, 0.5)
    # a whole scenario file may carry other keys
    assert FaultModel.from_dict({"name": "x", "loss": 0.1}, strict=False).loss == 0.1


@pytest.mark.parametrize("d, field", [
    ({"loss": 1.5}, "loss"),
    ({"loss": "0.3"}, "loss"),
    ({"duplicate": -0.1}, "duplicate"),
    ({"delay": [0.2, 0.1]}, "delay"),
    ({"delay": [1, 2, 3]}, "delay"),
    ({"delay": -1}, "delay"),
    ({"delay": 0.1, "delay_ms": 100}, "delay_ms"),
    ({"delay": {"dist": "weird"}}, "delay.dist"),
    ({"delay": {"dist": "uniform", "low": 1}}, "delay.high"),
    ({"delay": {"dist": "fixed", "value": 1, "x": 2}}, "delay.x"),
    ({"radio": "far"}, "radio"),
    ({"radio": "range:0"}, "radio"),
    ({"radio": 12}, "radio"),
    ({"requests": 1}, "requests"),
    ({"bogus": 1}, "bogus"),
    ({"partitions": {"start": 1}}, "partitions"),
    ({"partitions": [{"start": 1, "end": 2}]}, "partitions[0].groups"),
    ({"partitions": [{"start": 3, "end": 2, "groups": [[1], [2]]}]}, "partitions[0].end"),
    ({"partitions": [{"start": 1, "end": 2, "groups": [[1, 2]]}]}, "partitions[0].groups"),
    ({"partitions": [{"start": 1, "end": 2, "groups": [[1], [1]]}]}, "partitions[0].groups[1]"),
    ({"partitions": [{"start": 1, "end": 2, "groups": [[1], [2]], "x": 0}]}, "partitions[0].x"),
])
def test_errors_name_the_field(d, field):
    with pytest.raises(FaultConfigError) as e:
        FaultModel.from_dict(d)
    msg = str(e.value)
    assert msg.startswith(field + ":") and "\n" not in msg, msg


def test_same_seed_same_verdicts_and_rates():
    f = FaultModel.from_dict({"loss": 0.3, "delay": [0.02, 0.2], "duplicate": 0.1,
                              "reorder": 0.2})
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(7)
        runs.append([f.decide("a", "b", 0.0, rng) for _ in range(4000)])
    assert runs[0] == runs[1]
    verdicts = runs[0]
    lost = sum(v.dropped for v in verdicts) / len(verdicts)
    dup = sum(len(v.delays) == 2 for v in verdicts) / len(verdicts)
    assert 0.25 < lost < 0.35 and 0.05 < dup < 0.1
    delays = [d for v in verdicts for d in v.delays]
    assert min(delays) >= 0.02 and max(delays) > 0.2  # reordered copies get extra delay


def test_partition_heals_and_outsiders_hear_everyone():
    f = FaultModel.from_dict({"partitions": [{"start": 5, "end": 10,
                                              "groups": [[0, 1], [2, 3]]}]})
    rng = np.random.default_rng(0)
    assert f.decide("0", "2", 4.9, rng).delays == (0.0,)
    assert f.decide("0", "2", 5.0, rng).reason == "partition"
    assert f.decide("3", "1", 9.99, rng).reason == "partition"
    assert not f.decide("0", "1", 7, rng).dropped           # same group
    assert not f.decide("planner", "2", 7, rng).dropped     # in no group
    assert not f.decide("0", "2", 10.0, rng).dropped        # healed


def test_a_copy_out_of_reach_is_dropped_for_range_after_partitions():
    f = FaultModel.from_dict({"radio": "range:5", "partitions": [
        {"start": 0, "end": 10, "groups": [["a"], ["b"]]}]})
    rng = np.random.default_rng(0)
    assert f.decide("a", "c", 0, rng, in_range=False).reason == "range"
    assert f.decide("a", "b", 0, rng, in_range=False).reason == "partition"
    assert not f.decide("a", "c", 0, rng).dropped
    assert not f.is_clean and not f.radio_only
    assert FaultModel.from_dict({"radio": "range:5"}).radio_only
    assert FaultModel.from_dict({"radio": "full"}).is_clean


def test_delay_samples_are_non_negative():
    rng = np.random.default_rng(1)
    for d in (Delay("normal", 0.01, 0.1), Delay("exponential", 0.1), Delay("lognormal", 0.1, 1)):
        assert min(d.sample(rng) for _ in range(500)) >= 0


def test_link_faults_count_what_they_drop_and_duplicate_in_every_stats_given():
    links = LinkFaults.of({"loss": 0.3, "duplicate": 0.2,
                           "partitions": [{"start": 0, "end": 1, "groups": [["a"], ["b"]]}]},
                          np.random.default_rng(4))
    bus, dst = TransportStats(), TransportStats()
    cut = links.message("a", "b", 0.5, bus, dst)
    assert cut.dropped and cut.reason == "partition"
    verdicts = [links.message("a", "b", 2.0, bus, dst) for _ in range(2000)]
    lost = sum(v.dropped for v in verdicts)
    extra = sum(len(v.delays) - 1 for v in verdicts if not v.dropped)
    for stats in (bus, dst):
        assert (stats.partitioned, stats.lost, stats.duplicated) == (1, lost, extra)
    assert 400 < lost < 800 and extra > 0
    # the same seed and calls give the same verdicts as the model itself
    model, rng = links.model, np.random.default_rng(4)
    assert model.decide("a", "b", 0.5, rng) == cut
    assert [model.decide("a", "b", 2.0, rng) for _ in range(2000)] == verdicts


def test_link_faults_reach_requests_only_when_the_model_says_so():
    rng = np.random.default_rng(1)
    assert LinkFaults.of({"loss": 1.0}, rng).request("a", "b", 0.0) == 0.0
    assert LinkFaults.of({"loss": 1.0, "requests": True}, rng).request("a", "b", 0.0) is None
    assert LinkFaults.of({"delay": 0.25, "requests": True}, rng).request("a", "b", 0.0) == 0.25
    clean = LinkFaults.of(None, None)
    assert clean.clean and clean.message("a", "b", 0.0).delays == (0.0,)
    with pytest.raises(ValueError, match="rng"):
        LinkFaults.of({"loss": 0.1}, None)
