"""The registry of content actions, and how they map onto 100STYLE's content codes.

100STYLE records every style doing the same eight contents. Our style clips use these actions for
them (the codes' meanings are 100STYLE's own):

    FW  forward walking      -> walk_forward
    BW  backward walking     -> walk_backward
    FR  forward running      -> run
    BR  backward running     -> run_backward
    SW  sideways walking     -> sidestep_left / sidestep_right
    SR  sideways running     -> side_shuffle (quick sideways steps, either way)
    ID  idling               -> stand_idle
    TR1 transitions / turns  -> turn_around / walk_circle

The HumanML3D-layout corpus uses every action, including the ones no code names (gestures, jumps).
"""
from __future__ import annotations

from .context import ActionSpec
from .gestures import SPECS as _GESTURES
from .locomotion import SPECS as _LOCOMOTION

ACTIONS: dict[str, ActionSpec] = {spec.name: spec for spec in (*_LOCOMOTION, *_GESTURES)}
ACTION_NAMES = tuple(ACTIONS)

CONTENT_CODES = ("BR", "BW", "FR", "FW", "ID", "SR", "SW", "TR1")
CODE_ACTIONS: dict[str, tuple[str, ...]] = {
    "BR": ("run_backward",),
    "BW": ("walk_backward",),
    "FR": ("run",),
    "FW": ("walk_forward",),
    "ID": ("stand_idle",),
    "SR": ("side_shuffle",),
    "SW": ("sidestep_left", "sidestep_right"),
    "TR1": ("turn_around", "walk_circle"),
}
WALKING = ("walk_forward", "walk_backward", "sidestep_left", "sidestep_right", "walk_circle", "turn_around")


def get_action(name: str) -> ActionSpec:
    try:
        return ACTIONS[name]
    except KeyError:
        raise KeyError(f"unknown action {name!r}; known: {', '.join(ACTION_NAMES)}") from None
