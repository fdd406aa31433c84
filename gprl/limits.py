"""Limits on what an untrusted file may ask gprl to allocate or loop over.

A front, policy, data sidecar, model description or checkpoint is read from disk and may
come from anyone. Every size such a file sets is checked against these limits *before*
anything is allocated or iterated, so a 600-byte file cannot ask for gigabytes or hours.
The defaults are far above what the paper's benchmarks need (the Industrial Benchmark's
policies read 6 variables x 30 lags); a user with a larger problem raises one with the
environment variable named in the table (and in the error message):

============================  ==========  ====================================
limit                         default     environment variable
============================  ==========  ====================================
history (lags per variable)   1,000       ``GPRL_MAX_HISTORY``
variables of a front/policy   1,000       ``GPRL_MAX_VARIABLES``
policy inputs (vars x lags)   20,000      ``GPRL_MAX_INPUTS``
actions                       100         ``GPRL_MAX_ACTIONS``
entries of a front            10,000      ``GPRL_MAX_ENTRIES``
physics substeps per step     10,000      ``GPRL_MAX_SUBSTEPS``
episode length (horizon)      100,000     ``GPRL_MAX_HORIZON``
============================  ==========  ====================================
"""

from __future__ import annotations

import os

__all__ = ["LIMITS", "check_limit", "environment_count", "limit"]

#: name -> (default, environment variable, what is counted)
LIMITS = {
    "history": (1_000, "GPRL_MAX_HISTORY", "lags"),
    "variables": (1_000, "GPRL_MAX_VARIABLES", "variables"),
    "inputs": (20_000, "GPRL_MAX_INPUTS", "policy inputs (variables x lags)"),
    "actions": (100, "GPRL_MAX_ACTIONS", "actions"),
    "entries": (10_000, "GPRL_MAX_ENTRIES", "entries"),
    "substeps": (10_000, "GPRL_MAX_SUBSTEPS", "integration substeps per step"),
    "horizon": (100_000, "GPRL_MAX_HORIZON", "steps per episode"),
}


def environment_count(variable: str, default: int) -> int:
    """A positive integer from the environment variable ``variable``, else ``default``."""
    text = os.environ.get(variable)
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ValueError(f"{variable} must be a positive integer, got {text[:40]!r}; unset it or give one.")
    return value


def limit(name: str) -> tuple[int, str]:
    """The limit ``name`` now (its environment variable, else the default) and that variable's name."""
    default, variable, _ = LIMITS[name]
    return environment_count(variable, default), variable


def check_limit(name: str, value: int, what: str) -> int:
    """``value`` if it is within the limit ``name``, else a ValueError naming ``what`` and the variable."""
    bound, variable = limit(name)
    if value > bound:
        raise ValueError(f"{what} is {value:,}, more than the limit of {bound:,} {LIMITS[name][2]} "
                         f"(raise it with {variable}=N).")
    return value
