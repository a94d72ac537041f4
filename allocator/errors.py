"""The project's own exceptions.

Every error the library raises on bad input or a failed solve is an
:class:`AllocatorError`. The CLI turns any of them into one readable line and
exit code 2.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class AllocatorError(Exception):
    """Base class of every error raised by allocator."""


class ScenarioError(AllocatorError):
    """A scenario file is malformed, incomplete or inconsistent.

    ``path`` is the file, ``key`` the dotted key (``arms[2].torque_limit``) and
    ``why`` what is wrong with it.
    """

    def __init__(self, path: str, key: str, why: str) -> None:
        self.path, self.key, self.why = str(path), key, why
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{key}: {why}" if key else f"{where}{why}")


class ArgumentError(AllocatorError):
    """A command-line mistake: an unknown flag or choice, a missing or malformed value.

    ``flag`` is the option (``--method``) or argument (``scenario``), empty when the
    mistake is not one flag's; ``why`` what is wrong with it.
    """

    def __init__(self, flag: str, why: str) -> None:
        self.flag, self.why = flag, why
        super().__init__(f"{flag}: {why}" if flag else why)


class FrameNotFound(AllocatorError):
    """A frame named in a scenario does not exist in the robot model."""

    def __init__(self, robot: str, frame: str, available: Sequence[str]) -> None:
        self.robot, self.frame, self.available = robot, frame, list(available)
        super().__init__(
            f"frame '{frame}' not found in {robot}; frames are: {', '.join(self.available)}"
        )


class JointNotFound(AllocatorError):
    """A joint named in a scenario does not exist in the robot model."""

    def __init__(self, robot: str, joint: str, available: Sequence[str]) -> None:
        self.robot, self.joint, self.available = robot, joint, list(available)
        super().__init__(
            f"joint '{joint}' not found in {robot}; joints are: {', '.join(self.available)}"
        )


class Unreachable(AllocatorError):
    """Inverse kinematics found no configuration for an arm's grasp target."""

    def __init__(self, arm: str, t: float, distance: float) -> None:
        self.arm, self.t, self.distance = arm, t, distance
        super().__init__(
            f"arm '{arm}' cannot reach its grasp at t = {t:.4f} s: "
            f"closest pose is {distance:.3g} away (position [m] and rotation [rad] error)"
        )


class JointLimitViolated(AllocatorError):
    """The trajectory drives a joint outside its position limits."""

    def __init__(
        self, arm: str, joint: str, t: float, value: float, lower: float, upper: float
    ) -> None:
        self.arm, self.joint, self.t = arm, joint, t
        self.value, self.lower, self.upper = value, lower, upper
        super().__init__(
            f"arm '{arm}' joint '{joint}' leaves its limits at t = {t:.4f} s: "
            f"q = {value:.4f} rad, limits [{lower:.4f}, {upper:.4f}] rad"
        )


class SingularConfiguration(AllocatorError):
    """An arm's grasp Jacobian is (near) singular, so joint rates are not defined."""

    def __init__(self, arm: str, t: float, condition: float) -> None:
        self.arm, self.t, self.condition = arm, t, condition
        super().__init__(
            f"arm '{arm}' is near a singularity at t = {t:.4f} s: "
            f"Jacobian condition number {condition:.3g}"
        )


class Infeasible(AllocatorError):
    """A program has no feasible point, e.g. an arm cannot move itself."""


class SolverNotFound(AllocatorError):
    """The requested solver backend is unknown or not installed."""

    def __init__(self, name: str, installed: Sequence[str], hint: str = "") -> None:
        self.name, self.installed = name, list(installed)
        msg = f"solver '{name}' is not available; installed: {', '.join(self.installed) or 'none'}"
        super().__init__(msg + (f" ({hint})" if hint else ""))


class SolverFailed(AllocatorError):
    """A backend did not return an optimal solution.

    Keeps the program it was given, the backend's raw status, and ``outcome``: that
    status in one vocabulary (``infeasible``, ``unbounded`` or ``failed``), so that a
    caller can tell a program with no solution from a backend that gave up.
    """

    def __init__(self, solver: str, status: str, program: Any = None, why: str = "",
                 outcome: str = "failed") -> None:
        self.solver, self.status, self.program = solver, str(status), program
        self.outcome = outcome
        super().__init__(f"{solver} failed with status '{status}'" + (f": {why}" if why else ""))


class BranchJump(Unreachable):
    """IK, warm-started from the previous sample, landed on another branch (a joint jumped)."""

    def __init__(self, arm: str, joint: str, t_from: float, t: float, jump: float,
                 limit: float = 0.5) -> None:
        self.arm, self.t, self.distance = arm, t, jump
        self.joint, self.t_from, self.limit = joint, t_from, limit
        AllocatorError.__init__(
            self, f"arm '{arm}' cannot follow its grasp continuously: joint '{joint}' jumps "
            f"{jump:.3g} rad between t = {t_from:.4f} s and t = {t:.4f} s (more than "
            f"{limit} rad); raise the sample rate or check ik_seed")


class OutputError(AllocatorError):
    """A file or directory of the outputs cannot be written (permissions, disk full, …)."""


class SelfSupportWarning(UserWarning):
    """An arm cannot move itself (|τ'_i| > τ_max,i) at some samples: P0–P3′ are infeasible there."""


class LimitWarning(UserWarning):
    """A torque limit above what the arm's URDF says its joint can give (``<limit effort>``)."""


class ConditioningWarning(UserWarning):
    """An arm's grasp Jacobian is ill-conditioned (see `arms.model.WARN_CONDITION`) but usable."""


def close_match(name: str, known: Sequence[str]) -> str | None:
    """The known name closest to a misspelt ``name`` (difflib), or None."""
    import difflib

    close = difflib.get_close_matches(name, [str(k) for k in known], n=1)
    return close[0] if close else None


def suggest(name: str, known: Sequence[str], what: str = "known") -> str:
    """`` (did you mean 'x'?)`` for a close match, else ``; <what>: a, b, …`` (or nothing)."""
    close = close_match(name, known)
    if close is not None:
        return f" (did you mean '{close}'?)"
    return f"; {what}: {', '.join(known)}" if known else ""


class UnknownMetric(AllocatorError):
    """A study or a sweep was asked for a metric it does not know.

    ``key`` is where the name was given (``metrics``, ``--metrics``), ``name`` the name,
    ``known`` what may be asked for.
    """

    def __init__(self, key: str, name: str, known: Sequence[str]) -> None:
        self.key, self.name, self.known = key, name, list(known)
        close = close_match(name, self.known) if name else None
        what = f"unknown metric '{name}'" if name else "an empty metric name"
        hint = "" if close is None else f" (did you mean '{close}'?)"
        super().__init__(f"{key}: {what}{hint}; metrics are: {', '.join(self.known)}")
