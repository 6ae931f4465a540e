"""Choosing the plug-ins a vehicle flies: names -> factories, through Python entry points.

Why names chosen at start and not a parameter per slot: MAVLink parameters are floats, so a slot's choice would
be an index whose meaning depends on which packages happen to be installed (the same value flies a different
algorithm on another machine), and swapping an estimator in flight is not a thing to offer anyway. So the
choice is made when the vehicle starts, by name: ``autopilot sil|hil|run --plugin SLOT=NAME`` (repeatable)
and/or ``--plugins FILE.toml`` (a ``[plugins]`` table, ``slot = "name"``; a ``--plugin`` wins over the file),
``Sil(plugins={"attitude_estimator": "mahony"})`` in Python. What was chosen is told at boot (an announcement:
console, STATUSTEXT, flight log) whenever it is not the default set.

Every slot name is looked up in the entry-point group ``pyquad.<slot>`` (built-ins included: they are in
pyquad's own pyproject.toml); the result is checked against the slot's Protocol when the vehicle builds it.
Everything that can go wrong raises ``PluginError`` with one line saying what and what would be right.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Mapping
from pathlib import Path

from autopilot.core.slots import DEFAULTS, GROUP_PREFIX, SLOTS, Factory, PluginError


def available(slot: str) -> list[str]:
    """The names installed for ``slot``."""
    return sorted({ep.name for ep in importlib.metadata.entry_points(group=GROUP_PREFIX + slot)})


def load(slot: str, name: str) -> Factory:
    """The factory registered as ``name`` in ``pyquad.<slot>``."""
    if slot not in SLOTS:
        raise PluginError(f"no plug-in slot {slot!r}; slots: {', '.join(SLOTS)}")
    found = [ep for ep in importlib.metadata.entry_points(group=GROUP_PREFIX + slot) if ep.name == name]
    if not found:
        names = available(slot)
        raise PluginError(f"no {slot} plug-in named {name!r}; installed: {', '.join(names) or 'none'} "
                          f"(entry-point group {GROUP_PREFIX}{slot})")
    ep = found[0]
    try:
        factory: Factory = ep.load()  # (an entry point's object is Any: checked callable below)
    except Exception as e:  # an import error inside someone's package: say which, in one line
        first = str(e).splitlines()[0] if str(e) else ""
        raise PluginError(f"plug-in {slot}={name} ({ep.value}) does not load: {type(e).__name__}: {first}") from e
    if not callable(factory):
        raise PluginError(f"plug-in {slot}={name} ({ep.value}) is not callable: a factory taking the parameters "
                          f"is needed")
    return factory


def resolve(selection: Mapping[str, str | Factory] | None) -> dict[str, Factory]:
    """Factories for the slots ``selection`` names (slot -> plug-in name, or the factory itself: Python callers
    such as the Gymnasium environment fly a class of their own without registering it); slots not named are not
    in the result (the vehicle flies its built-in there, the same class the default name registers)."""
    selection = dict(selection or {})
    for slot, choice in selection.items():
        if slot not in SLOTS:
            raise PluginError(f"no plug-in slot {slot!r}; slots: {', '.join(SLOTS)}")
        if not isinstance(choice, str) and not callable(choice):
            raise PluginError(f"plug-in {slot}: {choice!r} is neither a name nor a factory taking the parameters")
    return {slot: load(slot, choice) if isinstance(choice, str) else choice for slot, choice in selection.items()}


def chosen(selection: Mapping[str, str | Factory] | None) -> dict[str, str]:
    """Every slot's name as flown: the selection over the defaults (a factory given itself: its qualified name)."""
    names = {slot: choice if isinstance(choice, str) else getattr(choice, "__qualname__", repr(choice))
             for slot, choice in (selection or {}).items()}
    return {**DEFAULTS, **names}


def describe(selection: Mapping[str, str | Factory] | None) -> list[str]:
    """The boot lines for a selection, one per slot not flying its default (none for the defaults): short, so that
    each fits one STATUSTEXT (50 characters) whole."""
    names = chosen(selection)
    return [f"Plug-in {slot}: {name}" for slot, name in names.items() if name != DEFAULTS[slot]]


def parse_assignment(text: str) -> tuple[str, str]:
    """``SLOT=NAME`` -> (slot, name); PluginError if it is not that shape or the slot does not exist."""
    slot, sep, name = text.partition("=")
    slot, name = slot.strip(), name.strip()
    if not sep or not slot or not name:
        raise PluginError(f"--plugin wants SLOT=NAME (slots: {', '.join(SLOTS)}), got {text!r}")
    if slot not in SLOTS:
        raise PluginError(f"no plug-in slot {slot!r} in --plugin {text}; slots: {', '.join(SLOTS)}")
    return slot, name


def read_file(path: Path) -> dict[str, str]:
    """A plug-ins file: TOML with a ``[plugins]`` table of ``slot = "name"`` (or those keys at the top)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ImportError:
            raise PluginError(f"{path}: reading TOML needs Python 3.11 or the tomli package") from None
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise PluginError(f"plug-ins file {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise PluginError(f"plug-ins file {path}: {e}") from None
    table = data.get("plugins", data)
    if not isinstance(table, dict):
        raise PluginError(f"plug-ins file {path}: [plugins] must be a table of slot = \"name\"")
    out = {}
    for slot, name in table.items():
        if slot not in SLOTS:
            raise PluginError(f"plug-ins file {path}: no slot {slot!r}; slots: {', '.join(SLOTS)}")
        if not isinstance(name, str) or not name:
            raise PluginError(f"plug-ins file {path}: {slot} must be a name in quotes, got {name!r}")
        out[slot] = name
    return out


def selection_from_args(assignments: list[str] | None, files: list[Path] | None = None) -> dict[str, str]:
    """The CLI's choice: the files in order, then each ``--plugin`` (the last word wins)."""
    out: dict[str, str] = {}
    for f in files or ():
        out.update(read_file(f))
    for text in assignments or ():
        slot, name = parse_assignment(text)
        out[slot] = name
    return out
