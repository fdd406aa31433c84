"""The operator roles of the generation loop: one protocol per role, and a check against it.

The loop (:mod:`gprl.search.loop`) fills six roles. For each one it makes exactly the calls
its protocol documents, and when a role is given as a class (a built-in, a plugin's class
loaded by name, or a class passed to ``GPRL(operators=...)``) it builds the operator with
the constructor arguments documented there. A plugin therefore needs nothing but the
protocol to replace an operator, and :func:`operator_problem` can say precisely what an
object lacks before the first generation runs, instead of a ``TypeError`` deep in the loop.

All roles take the run's single ``np.random.Generator`` explicitly, so a run is reproducible
from its seed and resumable from a checkpoint of that generator.
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from gprl.gp.individual import PolicyIndividual
from gprl.gp.primitive_set import PolicyPrimitiveSet

__all__ = [
    "ROLES",
    "CancellationOperator",
    "CrossoverOperator",
    "Initializer",
    "MutationOperator",
    "ReproductionOperator",
    "Role",
    "SelectionOperator",
    "operator_problem",
]


@runtime_checkable
class Initializer(Protocol):
    """Role ``init``: a brand-new random individual (the first population and the new-random share).

    Built from a class as ``cls(min_depth, max_depth, max_nodes, max_complexity,
    complexity_weights=weights)``. The loop calls ``init(primitive_set, rng, n_trees)``
    with one tree per action; the result has an invalid fitness.
    """

    def __call__(self, primitive_set: PolicyPrimitiveSet, rng: np.random.Generator,
                 n_trees: int = 1) -> PolicyIndividual: ...


@runtime_checkable
class SelectionOperator(Protocol):
    """Role ``selection``: parents for every other role.

    Built from a class as ``cls(tournament_size)``. The loop calls
    ``selection(population, k, rng)`` once per role and generation and uses the ``k``
    returned individuals (the individuals themselves; the other roles never change them).
    """

    def __call__(self, population: Sequence[PolicyIndividual], k: int,
                 rng: np.random.Generator) -> list[PolicyIndividual]: ...


@runtime_checkable
class CrossoverOperator(Protocol):
    """Role ``crossover``: two children from two selected parents.

    Built from a class as ``cls(limits, complexity_weights=weights)`` (``limits`` a
    :class:`~gprl.gp.complexity.TreeLimits`). The loop calls ``crossover(parent1, parent2,
    rng)`` and adds both returned children to the next population.
    """

    def __call__(self, parent1: PolicyIndividual, parent2: PolicyIndividual,
                 rng: np.random.Generator) -> tuple[PolicyIndividual, PolicyIndividual]: ...


@runtime_checkable
class ReproductionOperator(Protocol):
    """Role ``reproduction``: an individual carried into the next population.

    Built from a class as ``cls()``. The loop calls ``reproduction(individual, rng)``; an
    unchanged copy keeps its fitness and is not evaluated again.
    """

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator) -> PolicyIndividual: ...


@runtime_checkable
class CancellationOperator(Protocol):
    """Role ``cancellation``: a smaller individual that takes the same actions.

    Built from a class as ``cls(primitive_set, check_inputs, complexity_weights=weights,
    limits=limits)``, where ``check_inputs`` are ``(n, n_variables)`` policy inputs (start
    states and data states) to compare actions on. The loop calls
    ``cancellation(individual, rng)``; a result that keeps its fitness is not evaluated again.
    """

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator) -> PolicyIndividual: ...


@runtime_checkable
class MutationOperator(Protocol):
    """Role ``mutation``: local search in two steps, propose then pick.

    Built from a class as ``cls(n_mutation_copies)``. For each selected original the loop
    calls ``mutation(original, rng)`` for a list of proposals (fitness invalid), evaluates
    all proposals of the generation in one batch, then calls
    ``mutation.select_improvement(original, proposals)`` and puts a copy of the returned
    individual (the original or one of the proposals) into the next population. Proposals
    of the original's complexity that provably cannot beat it (their return bound fell to
    the original's fitness) are stopped unfinished and not passed: they could not be chosen.
    """

    def __call__(self, individual: PolicyIndividual,
                 rng: np.random.Generator) -> list[PolicyIndividual]: ...

    def select_improvement(self, original: PolicyIndividual,
                           proposals: Sequence[PolicyIndividual]) -> PolicyIndividual: ...


@dataclass(frozen=True)
class Role:
    """One role of the loop: its protocol, the calls the loop makes and how it builds a class.

    Attributes:
        protocol: the role's protocol class.
        calls: ``(method, the call as the loop writes it, number of positional arguments)``.
        constructor: the constructor call the loop makes for a class, as it reads in messages.
    """

    name: str
    protocol: type
    calls: tuple[tuple[str, str, int], ...]
    constructor: str


ROLES: dict[str, Role] = {
    role.name: role
    for role in (
        Role("init", Initializer, (("__call__", "init(primitive_set, rng, n_trees)", 3),),
             "cls(min_depth, max_depth, max_nodes, max_complexity, complexity_weights=weights)"),
        Role("selection", SelectionOperator,
             (("__call__", "selection(population, k, rng)", 3),), "cls(tournament_size)"),
        Role("crossover", CrossoverOperator,
             (("__call__", "crossover(parent1, parent2, rng)", 3),),
             "cls(limits, complexity_weights=weights)"),
        Role("reproduction", ReproductionOperator,
             (("__call__", "reproduction(individual, rng)", 2),), "cls()"),
        Role("cancellation", CancellationOperator,
             (("__call__", "cancellation(individual, rng)", 2),),
             "cls(primitive_set, check_inputs, complexity_weights=weights, limits=limits)"),
        Role("mutation", MutationOperator,
             (("__call__", "mutation(individual, rng)", 2),
              ("select_improvement", "mutation.select_improvement(original, proposals)", 2)),
             "cls(n_mutation_copies)"),
    )
}


def operator_problem(role: str, candidate: object) -> str | None:
    """Why ``candidate`` (a class or an instance) cannot fill ``role``, or ``None`` when it can.

    A class is checked on its methods without building it; an instance (or a plain
    function, for the roles that are only ``__call__``) on its bound methods. Each method
    the loop calls must exist and accept the loop's positional arguments.

    Raises:
        ValueError: ``role`` is not one of :data:`ROLES`.
    """
    if role not in ROLES:
        raise ValueError(f"unknown operator role {role!r}; roles are {', '.join(ROLES)}.")
    spec = ROLES[role]
    what = f"class {candidate.__name__}" if isinstance(candidate, type) else repr(candidate)
    for method, call, n_arguments in spec.calls:
        accepts = _accepts(candidate, method, n_arguments)
        if accepts is None:
            continue
        if accepts is False:
            shown = "it" if method == "__call__" else method
            return (f"{what} does not implement {spec.protocol.__name__}: {shown} cannot be "
                    f"called as {call}{_signature_note(candidate, method)}; the loop passes "
                    f"{n_arguments} positional argument(s).")
        if accepts == "missing":
            missing = "is not callable" if method == "__call__" else f"has no method {method}"
            return (f"{what} does not implement {spec.protocol.__name__}: it {missing}, but "
                    f"the loop calls {call}.")
    return None


def _accepts(candidate: object, method: str, n_arguments: int) -> bool | str | None:
    """Whether ``method`` takes ``n_arguments`` positional arguments; ``"missing"``; None: unknown."""
    function, n_bound = _method(candidate, method)
    if function is None:
        return "missing"
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):  # some builtins have no signature; trust them
        return None
    try:
        signature.bind(*[None] * (n_bound + n_arguments))
    except TypeError:
        return False
    return True


def _method(candidate: object, method: str) -> tuple[Any, int]:
    """The function behind ``candidate.method`` and how many arguments Python binds to it."""
    if not isinstance(candidate, type):
        if method == "__call__":
            return (candidate, 0) if callable(candidate) else (None, 0)
        bound = getattr(candidate, method, None)
        return (bound, 0) if callable(bound) else (None, 0)
    # A class: look the method up statically, since every class is callable (its type's
    # __call__ builds an instance) and instances of it need not be.
    for klass in candidate.__mro__:
        if klass is not object and method in vars(klass):
            attribute = vars(klass)[method]
            break
    else:
        return None, 0
    if isinstance(attribute, staticmethod):
        return attribute.__func__, 0
    if isinstance(attribute, classmethod):
        return attribute.__func__, 1
    return (attribute, 1) if callable(attribute) else (None, 0)


def _signature_note(candidate: object, method: str) -> str:
    """`` (its signature is (self, individual, rng))``: parameter names only, for a short message."""
    function, _ = _method(candidate, method)
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):
        return ""
    parameters = [parameter.replace(annotation=inspect.Parameter.empty) for parameter in signature.parameters.values()]
    bare = signature.replace(parameters=parameters, return_annotation=inspect.Signature.empty)
    return f" (its signature is {bare})"
