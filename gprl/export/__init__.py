"""Export a policy as code that runs where it is deployed: Python (numpy), C99, IEC 61131-3 ST.

Every exporter prints the same straight-line program (:func:`~gprl.export.lowering.lower_policy`),
which follows the policy's own evaluation step by step, so an exported function computes
the policy's actions: bit for bit in Python, and in C and Structured Text up to how their
math libraries round ``tanh``, ``exp``, ... (see each module).

>>> from gprl import Policy
>>> policy = Policy.from_strings("tanh(2.5 * theta + theta_dot)", ["theta", "theta_dot"], action_low=-1.0, action_high=1.0)
>>> print(next(line for line in export_policy(policy, "c").splitlines() if line.startswith("void")))
void gprl_policy(const double observation[2], double action[1])
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from gprl.export.c_code import c_source
from gprl.export.lowering import Program, lower_policy
from gprl.export.python_code import python_source
from gprl.export.structured_text import structured_text_source

if TYPE_CHECKING:
    from gprl.policy.policy import Policy

__all__ = ["DEFAULT_NAMES", "TARGETS", "Program", "export_policy", "lower_policy"]

#: printer of each target language
TARGETS: dict[str, Callable[..., str]] = {"python": python_source, "c": c_source, "st": structured_text_source}
#: the function (block) name each target uses unless told otherwise
DEFAULT_NAMES = {"python": "policy", "c": "gprl_policy", "st": "GPRL_POLICY"}


def export_policy(policy: Policy, target: str, *, name: str | None = None, header: str = "") -> str:
    """Source code of ``policy`` in ``target`` (``"python"``, ``"c"`` or ``"st"``).

    Args:
        name: the function's name (default :data:`DEFAULT_NAMES`).
        header: first line of the comment above the code (e.g. where the policy came from).

    Raises:
        ValueError: an unknown target, a name the language does not allow, or an
            expression with an operation no exporter can print.
    """
    if target not in TARGETS:
        raise ValueError(f"unknown export target {target!r}; choose one of {', '.join(TARGETS)}.")
    return TARGETS[target](lower_policy(policy), name or DEFAULT_NAMES[target], header=header)
