"""Keyboard shortcuts of an operator's browser: pause/resume, step, STOP ALL FISH.

viser 1.1.1 delivers key presses to Python through its command palette: a command
registered with a hotkey (``client.gui.add_command(label, hotkey=...)``) is triggered by
that key anywhere on the page except while typing in a text field (Mantine's
``useHotkeys`` ignores ``input``, ``textarea`` and ``select``), and listed in the palette
(Ctrl+K). The commands are client-scoped: only an operator's browser has them, and what
they send goes through :meth:`console.panel.Panel.submit` like a click on the button.

The keys avoid the ones viser's camera already uses (W, A, S, D, Q, E and the arrows),
and Space, which also presses a focused button. STOP ALL FISH stays the first button of
the panel: a key is a second way, not the only one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import viser
from viser._messages import HotkeyKey  # (viser exports the type only here)

from console.commands import Command, Pause, Start, Step, StopAll
from console.snapshot import RunState

if TYPE_CHECKING:
    from console.panel import Panel

__all__ = ["SHORTCUTS", "Shortcut", "add_shortcuts", "pause_or_resume"]


@dataclass(frozen=True, slots=True)
class Shortcut:
    """One key and the command it sends."""

    key: HotkeyKey
    label: str
    description: str


SHORTCUTS: tuple[Shortcut, ...] = (
    Shortcut("P", "Pause / resume", "Pause the run, or start it when it is not running"),
    Shortcut("N", "Step", "One control period, then pause"),
    Shortcut("escape", "STOP ALL FISH", "Stops every fish at once (simulator and tank)"),
)
"""The keys, in the order the command palette lists them."""


def pause_or_resume(state: RunState) -> Command:
    """What the pause/resume key sends in ``state``: Pause while running, else Start."""
    return Pause() if state is RunState.RUNNING else Start()


def add_shortcuts(panel: Panel, client: viser.ClientHandle) -> tuple[viser.CommandHandle, ...]:
    """Register the shortcuts in an operator's browser (nothing on a console that only
    replays: it has no run to steer)."""
    if not panel.live_controls:
        return ()
    commands: dict[HotkeyKey, Callable[[], Command]] = {
        "P": lambda: pause_or_resume(panel.session.latest.state),
        "N": Step,
        "escape": lambda: StopAll("STOP key pressed"),
    }
    handles = []
    for s in SHORTCUTS:
        handle = client.gui.add_command(
            s.label,
            description=s.description,
            hotkey=s.key,
            icon=viser.Icon.HAND_STOP if s.key == "escape" else viser.Icon.KEYBOARD,
        )
        make = commands[s.key]

        @handle.on_trigger
        def _(event: viser.CommandEvent, make: Callable[[], Command] = make) -> None:
            panel.submit(event.client_id, make(), client=event.client)

        handles.append(handle)
    return tuple(handles)
