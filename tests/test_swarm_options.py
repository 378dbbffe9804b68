"""The swarm's options schema (swarm/schema.py): the flags it declares, the options a command
line gives, the arguments that give a child process the same; and the choices as enums."""
from __future__ import annotations

import dataclasses

import pytest

from gcbha import flags
from gcbha.agents.options import Algorithm, GroupBid, Relay, Settle, Trips, bid_rule
from gcbha.agents.swarm_config import SwarmConfig
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.schema import Role, add_flags, flags_of, from_args, to_argv


def parser(role: Role) -> flags.Parser:
    p = flags.Parser(prog="t")
    add_flags(p, SwarmOptions, role)
    return p


def test_a_process_gets_every_option_the_launcher_passes_it():
    opts = SwarmOptions(swarm="s1", algorithm="cbba", request_group=80.0, group_bid="route",
                        estimator="manhattan", seed=9, quiet=2.25, rebroadcast=0.5,
                        dead_after=4.0, time_unit=0.2, relay="off", run="abc", online=True,
                        swarm_key="secret")
    back = SwarmOptions(**from_args(SwarmOptions, parser(Role.PROCESS).parse_args(
        to_argv(opts)), Role.PROCESS))
    # everything but the key (passed by environment) and the launcher's own time limit
    assert back == dataclasses.replace(opts, swarm_key=None)
    assert "secret" not in to_argv(opts)


def test_defaults_round_trip_and_flags_of_one_role_only():
    assert SwarmOptions(**from_args(SwarmOptions, parser(Role.PROCESS).parse_args(
        to_argv(SwarmOptions())), Role.PROCESS)) == SwarmOptions()
    launcher = {flag.name for _, flag in flags_of(SwarmOptions, Role.LAUNCHER)}
    process = {flag.name for _, flag in flags_of(SwarmOptions, Role.PROCESS)}
    assert "--time-limit" in launcher - process
    assert {"--run", "--quiet-period", "--group-bid", "--swarm"} <= process - launcher
    assert {"--relay", "--algorithm", "--seed", "--online"} <= launcher & process


def test_choices_become_enums_and_still_equal_their_strings():
    opts = SwarmOptions(relay="on", algorithm="cbga", group_bid="carry", estimator="eq8")
    assert opts.relay is Relay.ON and opts.relay == "on" and opts.algorithm is Algorithm.CBGA
    cfg = opts.swarm_config(_Instance())
    assert cfg.relay is Relay.ON and cfg.settle is Settle.VIEW and cfg.trips is Trips.MULTI
    assert cfg.bid_rule is GroupBid.CARRY
    assert bid_rule(None, "one") is GroupBid.VIRTUAL and bid_rule(None, Trips.MULTI) == "carry"
    with pytest.raises(ValueError, match="relay: 'sometimes' is not one of auto, on, off"):
        SwarmOptions(relay="sometimes")
    with pytest.raises(ValueError, match="settle: 'never'"):
        SwarmConfig(settle="never")


@pytest.mark.parametrize("argv, flag", [(["--relay", "sometimes"], "--relay"),
                                        (["--algorithm", "ncar"], "--algorithm"),
                                        (["--seed", "-1"], "--seed")])
def test_a_bad_flag_value_is_one_line_naming_the_flag(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        parser(Role.LAUNCHER).parse_args(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and flag in err and len(err.splitlines()) == 1


class _Params:
    request_group, lam, capacity = 50.0, 0.1, True


class _Instance:
    params = _Params()
