"""The few error types of the onboard agent.

Three families, kept apart on purpose:
- ``MissionError``: the operator gave bad input (a mission template, a command).
- ``PeerProtocolError``: a peer or the autopilot sent something malformed.
- anything else is our bug and is allowed to propagate.
"""

from __future__ import annotations


class AgentError(Exception):
    """Base of every error this package raises on purpose."""


class MissionError(AgentError):
    """The operator's mission template or command is invalid.

    ``source`` names the file (or message), ``path`` the field path inside it
    (for example ``targets[3].position``) and the message says what was expected.
    """

    def __init__(self, message: str, *, source: str = "<mission>", path: str = "", line: int | None = None) -> None:
        self.source = source
        self.path = path
        self.detail = message
        self.line = line
        self.problems: tuple[MissionError, ...] = (self,)
        where = f"{source}:{line}: " if line else f"{source}: "
        super().__init__(where + (f"{path}: " if path else "") + message)


class MissionErrors(MissionError):
    """Several problems in one template, all reported at once (``problems``, in file order).

    ``source``, ``path``, ``detail`` and ``line`` are those of the first problem;
    the text has one line per problem, then how many more were not listed.
    """

    def __init__(self, problems: list[MissionError], *, suppressed: int = 0) -> None:
        first = problems[0]
        super().__init__(first.detail, source=first.source, path=first.path, line=first.line)
        self.problems = tuple(problems)
        self.suppressed = suppressed
        more = f"\n({suppressed} more problems not listed)" if suppressed else ""
        self.args = (f"{len(problems) + suppressed} problems:\n" + "\n".join(str(p) for p in problems) + more,)


class UnreachableError(MissionError):
    """A point cannot be reached from another without crossing a no-fly zone."""


class PeerProtocolError(AgentError):
    """A message from a peer, the GCS or the autopilot is malformed or forged."""


class PlanningError(AgentError):
    """The planning core was called with inputs that break its contract."""


class UnreachableErrors(MissionErrors, UnreachableError):
    """Several problems, every one an ``UnreachableError``."""


def mission_errors(problems: list[MissionError], *, suppressed: int = 0) -> MissionError:
    """The one error to raise for ``problems`` (in file order): itself if alone, else all of them."""
    if len(problems) == 1 and not suppressed:
        return problems[0]
    unreachable = all(isinstance(p, UnreachableError) for p in problems)
    return (UnreachableErrors if unreachable else MissionErrors)(problems, suppressed=suppressed)
