"""The tick's value types: the fast constructors build the same frozen objects as the dataclasses."""
from __future__ import annotations

import dataclasses

import pytest

from fc_companion.datatypes import (Command, ControlDiagnostics, Reference, VehicleState, make_command,
                                    make_diagnostics, make_reference, make_state)

V3 = (0.1, -0.2, 0.3)
V6 = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
DIAG = (V6, V6, V6, V6, V6, "solved", 2, True, False, True)
CASES = [
    (VehicleState, make_state, (1.5, V3, V3, V3, V3)),
    (Reference, make_reference, (2.0, V3, V3, V3, 0.4, 0.5, 0.6)),
    (ControlDiagnostics, make_diagnostics, DIAG),
    (Command, make_command, (3.0, 9.81, V3, V3, V3, V3, ControlDiagnostics(*DIAG), (1.0, 0.0, 0.0, 0.0))),
]


@pytest.mark.parametrize("cls,make,args", CASES, ids=[c[0].__name__ for c in CASES])
def test_fast_constructor_builds_the_same_frozen_object(cls, make, args):
    fast, slow = make(*args), cls(*args)
    assert type(fast) is cls
    assert fast == slow and repr(fast) == repr(slow)
    assert dataclasses.astuple(fast) == dataclasses.astuple(slow)
    assert hash(fast) == hash(slow)
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(fast, name, 0.0)
    assert dataclasses.replace(fast, **{name: 7.0}) == dataclasses.replace(slow, **{name: 7.0})


def test_fast_constructor_takes_every_field_positionally():
    with pytest.raises(TypeError):
        make_command(3.0, 9.81, V3, V3, V3, V3)          # diag and attitude_q have no default here
    with pytest.raises(TypeError):
        make_state(1.0, V3, V3, V3, V3, V3)
