"""Genetic programming on typed policy trees: primitives, complexity, operators, hall of fame.

Nothing here knows about torch, environments or reinforcement learning; the fitness module
joins these trees with world models.
"""

from gprl.gp.complexity import (
    ComplexityWeights,
    TreeLimits,
    individual_complexity,
    tree_complexity,
    within_limits,
)
from gprl.gp.individual import (
    PolicyFitness,
    PolicyIndividual,
    check_tree,
    tree_from_prefix_string,
    tree_to_text,
)
from gprl.gp.init import GrowInitializer, grow_tree
from gprl.gp.operators import (
    GaussianConstantMutation,
    NewRandom,
    Operator,
    Reproduction,
    SubtreeCrossover,
    TournamentSelection,
    python_random_from,
)
from gprl.gp.hall_of_fame import HallOfFameEntry, ParetoHallOfFame
from gprl.gp.primitive import Constant, Primitive
from gprl.gp.primitive_set import PolicyPrimitiveSet, default_primitive_set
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

__all__ = [
    "ROLES",
    "CancellationOperator",
    "ComplexityWeights",
    "Constant",
    "CrossoverOperator",
    "GaussianConstantMutation",
    "GrowInitializer",
    "NewRandom",
    "Operator",
    "HallOfFameEntry",
    "Initializer",
    "MutationOperator",
    "ParetoHallOfFame",
    "PolicyFitness",
    "PolicyIndividual",
    "PolicyPrimitiveSet",
    "Primitive",
    "Reproduction",
    "ReproductionOperator",
    "SelectionOperator",
    "SubtreeCrossover",
    "TournamentSelection",
    "TreeLimits",
    "check_tree",
    "default_primitive_set",
    "grow_tree",
    "individual_complexity",
    "operator_problem",
    "tree_complexity",
    "tree_from_prefix_string",
    "tree_to_text",
    "python_random_from",
    "within_limits",
]
