"""Fault scenario files: every field checked, one line naming the file and the field."""
from __future__ import annotations

import numpy as np
import pytest

from gcbha.swarm.scenario import ScenarioError, builtin_names, link_faults, load_scenario

IDS = [0, 1, 2, 3]

BAD = [
    ("link = 5", "link"),
    ("crash = 5", "crash"),
    ("crash = [5]", "crash[0]"),
    ("[link]\npartitions = 5", "link.partitions"),
    ("[link]\npartitions = [5]", "link.partitions[0]"),
    ("[[crash]]\nat = 1.0\nids = 3", "crash[0].ids"),
    ("[[crash]]\nat = 1.0\ncount = true", "crash[0].count"),
    ("[[crash]]\nat = nan\ncount = 1", "crash[0].at"),
    ("[[crash]]\nat = inf\ncount = 1", "crash[0].at"),
    ("[[crash]]\nat = 1.0\ncount = 1\nrestart_after = nan", "crash[0].restart_after"),
    ("[[crash]]\nat = 1.0\nids = [1.7]", "crash[0].ids"),
    ("[[crash]]\nat = 1.0\nids = [9]", "no robot 9"),
    ("[[crash]]\nat = true\ncount = 1", "crash[0].at"),
    ("[[crash]]\nids = [1]", "crash[0].at"),
    ("[[crash]]\nat = 1\nids = [1]\nwhen = 2", "crash[0].when"),
    ("[link]\ndelay_ms = 1e300", "link.delay"),
    ("[link]\nloss = nan", "link.loss"),
    ("[link]\nloss = 2", "link.loss"),
    ("[[link.partitions]]\nstart = 1\nend = 2\ngroups = [[0, 1], [2, 7]]", "no robot 7"),
    ("[[link.partitions]]\nstart = nan\nend = 2\ngroups = \"halves\"", "partitions[0]"),
    ("name = 3", "name"),
    ("colour = 'red'", "colour"),
]


@pytest.mark.parametrize("text,field", BAD)
def test_a_bad_field_is_one_line_naming_the_file_and_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path, IDS, np.random.default_rng(0))
    msg = str(err.value)
    assert str(path) in msg and field in msg and "\n" not in msg


def test_unreadable_files_say_so(tmp_path):
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    for spec in (binary, tmp_path, tmp_path / "missing.toml"):
        with pytest.raises(ScenarioError) as err:
            load_scenario(spec, IDS, np.random.default_rng(0))
        assert str(spec) in str(err.value)


@pytest.mark.parametrize("name", builtin_names())
def test_the_built_in_scenarios_load(name):
    sc = load_scenario(name, list(range(20)), np.random.default_rng(1))
    assert sc.name == name


def test_times_are_converted_once_to_the_loops_clock():
    """Delays (thousandths of a time unit) and partitions (time units) scale alike, in one
    process and over Zenoh: 0.05 s per time unit makes lossy-30's 20-200 ms 1-10 ms."""
    sc = load_scenario("lossy-30", IDS, np.random.default_rng(0))
    model = link_faults(sc.link, 0.05)
    assert model.delay.dist == "uniform"
    assert model.delay.a == pytest.approx(0.020 * 0.05)
    assert model.delay.b == pytest.approx(0.200 * 0.05)
    part = load_scenario("partition-heal", IDS, np.random.default_rng(0))
    p0 = part.link["partitions"][0]
    moved = link_faults(part.link, 0.5).partitions[0]
    assert (moved.start, moved.end) == (p0["start"] * 0.5, p0["end"] * 0.5)
