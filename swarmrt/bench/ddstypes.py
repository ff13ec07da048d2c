"""The Cyclone DDS type of the transport benchmark (imported only when cyclonedds is installed).

No ``from __future__ import annotations`` here: cyclonedds resolves the field annotations at
class creation, so they must be real objects, not strings.
"""

from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import sequence, uint8


@dataclass
class Blob(IdlStruct, typename="swarmrt_bench::Blob"):
    """An opaque payload, the size of one swarmrt estimate message (``sequence<octet>``)."""

    data: sequence[uint8]


#: reliable, keep-all: nothing is lost, a full writer blocks up to 1 s
QOS = Qos(Policy.Reliability.Reliable(max_blocking_time=1_000_000_000), Policy.History.KeepAll)
