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
)
from gprl.gp.hall_of_fame import HallOfFameEntry, ParetoHallOfFame
from gprl.gp.primitive import Constant, Primitive
from gprl.gp.primitive_set import PolicyPrimitiveSet, default_primitive_set

__all__ = [
    "ComplexityWeights",
    "Constant",
    "GaussianConstantMutation",
    "GrowInitializer",
    "NewRandom",
    "Operator",
    "HallOfFameEntry",
    "ParetoHallOfFame",
    "PolicyFitness",
    "PolicyIndividual",
    "PolicyPrimitiveSet",
    "Primitive",
    "Reproduction",
    "SubtreeCrossover",
    "TournamentSelection",
    "TreeLimits",
    "check_tree",
    "default_primitive_set",
    "grow_tree",
    "individual_complexity",
    "tree_complexity",
    "tree_from_prefix_string",
    "tree_to_text",
    "within_limits",
]
