"""The operators of one run: every role filled by a built-in, a plugin name, a class or an instance.

``GPRL(operators={...})`` maps a role (:data:`gprl.gp.roles.ROLES`) to a registered name in
the ``gprl.operators`` entry-point group, an operator class or a ready instance; roles not
named get the paper's built-ins. Classes, whichever way they come, are built with the
arguments the role's protocol documents, so a plugin's subclass of a built-in receives the
same settings the built-in would. Each object is checked against its role's protocol before
the run starts; an error names the role, the object and what it lacks.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gprl import plugins
from gprl.gp.cancellation import AutoCancellation
from gprl.gp.init import GrowInitializer
from gprl.gp.operators import (
    GaussianConstantMutation,
    Reproduction,
    SubtreeCrossover,
    TournamentSelection,
)
from gprl.gp.roles import (
    ROLES,
    CancellationOperator,
    CrossoverOperator,
    Initializer,
    MutationOperator,
    ReproductionOperator,
    SelectionOperator,
    operator_problem,
)

GROUP = "gprl.operators"

#: The paper's operator for each role, in the order the roles are built.
BUILT_IN_OPERATORS: dict[str, type] = {
    "init": GrowInitializer,
    "selection": TournamentSelection,
    "crossover": SubtreeCrossover,
    "reproduction": Reproduction,
    "cancellation": AutoCancellation,
    "mutation": GaussianConstantMutation,
}

#: How each role's class is built: positional and keyword arguments, set up by the run.
ConstructorArguments = Mapping[str, tuple[tuple[Any, ...], Mapping[str, Any]]]


@dataclass(frozen=True)
class OperatorSet:
    """One operator per role; the loop calls them only through their role's protocol."""

    init: Initializer
    selection: SelectionOperator
    crossover: CrossoverOperator
    reproduction: ReproductionOperator
    cancellation: CancellationOperator
    mutation: MutationOperator


def build_operators(chosen: Mapping[str, Any] | None, arguments: ConstructorArguments) -> OperatorSet:
    """Fill every role from ``chosen`` (name, class or instance) or the built-in.

    Raises:
        ValueError: ``chosen`` names a role that does not exist.
        UnknownNameError: no operator of that name is registered.
        PluginError: a registered operator fails to import or does not implement its role.
        TypeError: a class or instance does not implement its role, or a class cannot be
            built with the role's constructor arguments.
    """
    chosen = dict(chosen or {})
    unknown = sorted(set(chosen) - set(ROLES))
    if unknown:
        raise ValueError(
            f"unknown operator role(s) {', '.join(unknown)} in operators=; "
            f"roles are {', '.join(sorted(ROLES))}."
        )
    built = {}
    for role, default in BUILT_IN_OPERATORS.items():
        positional, keywords = arguments[role]
        built[role] = operator_for(role, chosen.get(role, default), positional, keywords)
    return OperatorSet(**built)


def operator_for(role: str, choice: Any, positional: tuple[Any, ...], keywords: Mapping[str, Any]) -> Any:
    """The operator for ``role``: load a name, build a class, or check an instance."""
    if isinstance(choice, str):
        choice = plugins.load(GROUP, choice, check=lambda loaded: _class_problem(role, loaded))
    problem = operator_problem(role, choice)
    if problem is not None:
        raise TypeError(
            f"operator for role {role!r}: {problem} Pass a registered name, a class or an "
            f"instance implementing gprl.gp.{ROLES[role].protocol.__name__}."
        )
    if not isinstance(choice, type):
        return choice
    _check_constructor(role, choice, positional, keywords)
    return choice(*positional, **keywords)


def _class_problem(role: str, loaded: object) -> str | None:
    """Why an entry point's object cannot fill ``role``: it must be a class implementing it."""
    if not isinstance(loaded, type):
        return (f"expected an operator class for role {role!r} "
                f"(gprl.gp.{ROLES[role].protocol.__name__}), got {type(loaded).__name__} {loaded!r}")
    return operator_problem(role, loaded)


def _check_constructor(role: str, cls: type, positional: tuple[Any, ...], keywords: Mapping[str, Any]) -> None:
    try:
        signature = inspect.signature(cls)
    except (TypeError, ValueError):  # no introspectable signature: let the call speak
        return
    try:
        signature.bind(*positional, **keywords)
    except TypeError as error:
        raise TypeError(
            f"operator class {cls.__name__} for role {role!r} cannot be built as "
            f"{ROLES[role].constructor} ({error}; its signature is {signature}); the loop "
            f"builds every class of this role that way, so accept those arguments "
            f"(or pass an instance instead of the class)."
        ) from error
