"""Transport: validated messages between topics, in one process or across many.

- ``base``: the ``Transport`` interface both transports implement, and its exceptions;
- ``messages``: the msgpack envelope, typed bodies (``Body``, registered by their owners as
  a ``protocol``), HMAC, the never-raising ``Decoder``; ``freshness``: replay and skew checks;
- ``faults``: the seeded ``FaultModel`` (loss, delay, duplication, reordering, partitions,
  communication range) both transports apply;
- ``memory``: ``MemoryBus``, the in-process bus; ``clock``: the virtual-time loop it runs on;
- ``zenoh``: ``ZenohTransport``, ``start_router``, ``zenoh_config`` (imported on demand, so
  the in-process swarm never loads Zenoh); ``router`` and ``probe``: small CLIs.

Knows nothing of auctions, agents or planners. In one process::

    bus = MemoryBus("demo", np.random.default_rng(seed), faults_dict, decoder=Decoder("demo", protocol=P))
    robot = bus.endpoint("3")
    robot.subscribe_messages("state", lambda topic, msg: ...)   # runs in the loop
    sender = Sender("demo", 3, inc=0, protocol=P)              # P: type -> Body
    await robot.publish("state", sender.encode("state", body, loop.time()))
    run_virtual(main())                                         # on the virtual clock

Across processes the same calls go to ``await ZenohTransport.open("3", "demo",
router="tcp/127.0.0.1:7447", decoder=Decoder("demo", key, protocol=P))``.
"""

from .base import (
    NoResponder,
    RequestFailed,
    RequestTimeout,
    Subscription,
    Transport,
    TransportClosed,
    TransportError,
    TransportStats,
)
from .clock import VirtualTimeLoop, run, run_realtime, run_virtual
from .faults import FaultConfigError, FaultModel
from .memory import MemoryBus, MemoryEndpoint
from .messages import Decoder, Invalid, Message, Sender, encode

__all__ = [
    "Decoder", "FaultConfigError", "FaultModel", "Invalid", "MemoryBus", "MemoryEndpoint",
    "Message", "NoResponder", "RequestFailed", "RequestTimeout", "Sender", "Subscription",
    "Transport", "TransportClosed", "TransportError", "TransportStats", "VirtualTimeLoop",
    "encode", "run", "run_realtime", "run_virtual",
]
