"""Which channel of a logger's file is which wheel: a vehicle's `channel_map`.

For each wheel, a channel name, or a regular expression that must match exactly one channel
(the whole name: ``.*_FL$`` or ``WhlCntr_FL``). Patterns run on RE2 (google-re2), whose
matching takes time linear in the name whatever the pattern: with Python's backtracking `re`,
``(a+)+`` against a 30-character name held the web process (and its GIL) for a minute
(issue 22, defect 1). RE2 has no backreferences or lookarounds; a pattern with one is refused
when the map is set. The default maps each wheel to a channel of its
own name. A wheel whose entry matches no channel is absent from the drive (loggers record 1-4
wheels); a file where no wheel matches is refused with the file's channel names and the ones
that look like wheels, so the fix can be read off the message.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import re2

from app.core.errors import BadInputError
from app.pipeline.vehicle import WHEELS

DEFAULT_CHANNEL_MAP: dict[str, str] = {w: w for w in WHEELS}
MAX_PATTERN_CHARS = 200


def check_channel_map(value: Any, where: str = "channel_map") -> dict[str, str] | None:
    """A channel map as given to the API or a form field, validated; None for "the default".
    Errors name the wheel: ``channel_map.FL: not a regular expression: ...``."""
    if value is None or value == {}:
        return None
    if not isinstance(value, dict):
        raise BadInputError(f"{where} must be a JSON object of wheel -> channel name or pattern")
    out = {}
    for wheel, pattern in value.items():
        if wheel not in WHEELS:
            raise BadInputError(f"{where}: unknown wheel {str(wheel)[:20]!r} (FL, FR, RL, RR)")
        if not isinstance(pattern, str) or not pattern or "\x00" in pattern:
            raise BadInputError(f"{where}.{wheel} must be a channel name or a regular expression")
        if len(pattern) > MAX_PATTERN_CHARS:
            raise BadInputError(f"{where}.{wheel} is longer than {MAX_PATTERN_CHARS} characters")
        problem = pattern_problem(pattern)
        if problem is not None:
            raise BadInputError(f"{where}.{wheel}: {problem}")
        out[wheel] = pattern
    return out


def matches(pattern: str, names: Sequence[str]) -> list[str]:
    """The channels `pattern` names: the one of that exact name, else every full match."""
    if pattern in names:
        return [pattern]
    compiled = _compiled(pattern)
    return [n for n in names if compiled.fullmatch(n)]


def _options() -> re2.Options:
    options = re2.Options()
    options.log_errors = False  # a bad pattern is the user's answer, not a line on stderr
    return options


_OPTIONS = _options()


def _compiled(pattern: str) -> Any:
    return re2.compile(pattern, _OPTIONS)


def pattern_problem(pattern: str) -> str | None:
    """Why `pattern` is not a usable channel pattern, or None."""
    try:
        _compiled(pattern)
    except re2.error as exc:
        reason = exc.args[0].decode() if exc.args and isinstance(exc.args[0], bytes) else exc
        return f"not a regular expression RE2 accepts: {reason}"
    return None


def resolve(
    names: Sequence[str], channel_map: Mapping[str, str] | None, what: str = "MDF file"
) -> dict[str, str]:
    """wheel -> the file's channel for it. Refused: a pattern matching several channels, two
    wheels on one channel, or no wheel matching at all (with the channels that look like
    wheels)."""
    mapping = dict(channel_map or DEFAULT_CHANNEL_MAP)
    out: dict[str, str] = {}
    for wheel, pattern in mapping.items():
        found = matches(pattern, names)
        if len(found) > 1:
            raise BadInputError(
                f"{what}: channel_map.{wheel} ({pattern!r}) matches {len(found)} channels: "
                f"{_quoted(found)}; it must match exactly one"
            )
        if found:
            out[wheel] = found[0]
    taken: dict[str, str] = {}
    for wheel, name in out.items():
        if name in taken:
            raise BadInputError(f"{what}: {taken[name]} and {wheel} both map to channel {name!r}")
        taken[name] = wheel
    if not out:
        raise BadInputError(_no_match_message(names, mapping, what))
    return out


def likely_channels(names: Sequence[str]) -> dict[str, str]:
    """For each wheel, the one channel whose name ends in it (``WhlCntr_FL``, ``ABS.fl``)."""
    out = {}
    for wheel in WHEELS:
        ending = re.compile(rf"(^|[^A-Za-z]){wheel}$", re.IGNORECASE)
        found = [n for n in names if ending.search(n)]
        if len(found) == 1:
            out[wheel] = found[0]
    return out


def _no_match_message(names: Sequence[str], mapping: Mapping[str, str], what: str) -> str:
    shown = ", ".join(f"{w}: {p!r}" for w, p in mapping.items())
    message = f"{what} has no channel its channel_map names ({shown}); its channels: "
    message += _quoted([n for n in names if n not in ("time", "t")]) or "none"
    likely = likely_channels(names)
    if likely:
        guess = ", ".join(f'"{w}": "{n}"' for w, n in likely.items())
        message += f". Likely wheels: set the vehicle's channel_map to {{{guess}}}"
    return message


def _quoted(names: Sequence[str], at_most: int = 12) -> str:
    shown = [n if len(n) <= 40 else n[:40] + "..." for n in list(names)[:at_most]]
    more = f" and {len(names) - at_most} more" if len(names) > at_most else ""
    return ", ".join(shown) + more
