"""Compiling GP trees into the register programs of :mod:`gprl.search.programs`.

Each tree is split into programs at its *external* nodes (those the kernel cannot compute
exactly; see :mod:`gprl.search.programs`): the subtrees below such a node are programs of
their own, whose outputs the node's torch function combines. A program's registers are its
tree's node positions, and its instructions run in reversed prefix order, so every argument
is computed before its parent. Local-search copies share their original's shape (node names
in prefix order) and differ only in their constants, so each shape is worked out once
(:class:`_Shape`) and all its trees are laid out together with numpy.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gprl.gp.primitive import CONSTANT_NAME, Constant
from gprl.search.programs import (
    ABS, ADD, AND, CONSTANT, DIV, EXTERNAL, GT, IF, LT, MUL, OR, SUB, TANH, VARIABLE, ProgramTables, TreePrograms,
)


def exact_operations(primitives: Mapping[str, Any], *, kernel_tanh: bool = False) -> tuple[dict[str, int], float]:
    """The kernel's code of each primitive it computes exactly as the primitive's torch form,
    and the protected division's epsilon.

    A primitive qualifies only if its torch callable *is* the built-in one (a user's own
    ``add`` does not), so a replaced primitive never silently runs built-in arithmetic.
    ``kernel_tanh`` adds the built-in ``tanh``, computed by the C library's ``tanhf``: within
    an ulp of torch's, but not bit for bit (for fitness functions that need no torch-exact
    values, such as a regression error).
    """
    from gprl.gp import builtins

    plain = {"add": (operator.add, ADD), "sub": (operator.sub, SUB), "mul": (operator.mul, MUL),
             "abs": (builtins._torch_abs, ABS), "if_then_else": (builtins._torch_if_then_else, IF),
             "gt": (operator.gt, GT), "lt": (operator.lt, LT), "and_": (operator.and_, AND),
             "or_": (operator.or_, OR)}
    codes, epsilon = {}, 0.0
    for name, primitive in primitives.items():
        function = getattr(primitive, "torch", None)
        if name in plain and function is plain[name][0]:
            codes[name] = plain[name][1]
        elif kernel_tanh and name == "tanh" and function is builtins._torch_tanh:
            codes[name] = TANH
        elif (name == "div" and isinstance(function, functools.partial)
              and function.func is builtins._torch_protected_div and not function.args
              and set(function.keywords) == {"epsilon"}):
            codes[name], epsilon = DIV, float(function.keywords["epsilon"])
    return codes, epsilon


class ShapeMemo:
    """The shapes that earlier :func:`compile_programs` calls worked out, for a search to reuse.

    A search compiles the trees it has not scored yet every generation. Most of them are
    local-search copies of the best individuals, whose shapes were worked out when those were
    first scored, generations before. A memo serves one primitive set at a time: a change
    of its variables or primitives (or of ``kernel_tanh``) starts it afresh, and so does
    growing past ``max_shapes``. A copy sent to another process starts empty.
    """

    def __init__(self, max_shapes: int = 20_000) -> None:
        self.max_shapes = max_shapes
        self._key: tuple | None = None
        self._compiler: _ShapeCompiler | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {"max_shapes": self.max_shapes, "_key": None, "_compiler": None}

    def compiler(self, primitive_set: Any, codes: Mapping[str, int]) -> _ShapeCompiler:
        """The compiler holding this primitive set's shapes (a new one if the set changed)."""
        # ids are of objects the compiler holds on to, so they cannot be reused by new ones
        key = (id(primitive_set), tuple(primitive_set.variable_names), tuple(sorted(codes.items())),
               tuple((name, id(getattr(primitive, "torch", None))) for name, primitive in primitive_set.primitives.items()))
        if self._compiler is None or key != self._key or len(self._compiler._shapes) > self.max_shapes:
            self._key, self._compiler = key, _ShapeCompiler(primitive_set, codes)
        return self._compiler


def compile_programs(trees: Sequence[Sequence[Any]], groups: np.ndarray, primitive_set: Any, *,
                     n_groups: int, kernel_tanh: bool = False, shapes: ShapeMemo | None = None) -> TreePrograms:
    """Register programs for ``trees``; tree ``t`` reads input slab ``groups[t]``.

    Each tree is split into programs at its external nodes (see the module docstring). The
    programs of a tree depend only on its *shape*, its node names in prefix order, except for
    the constants' values; local-search copies share their original's shape, so a shape is
    worked out once (:class:`_Shape`) and its trees are laid out together with numpy.
    ``shapes`` keeps the shapes for later calls (a search's next generations).
    """
    codes, epsilon = exact_operations(primitive_set.primitives, kernel_tanh=kernel_tanh)
    compiler = _ShapeCompiler(primitive_set, codes) if shapes is None else shapes.compiler(primitive_set, codes)
    by_shape: dict[tuple[str, ...], list[int]] = {}
    for index, tree in enumerate(trees):
        by_shape.setdefault(tuple([node.name for node in tree]), []).append(index)
    n_trees = len(trees)
    groups = np.asarray(groups, dtype=np.int64)
    # The layout: trees shape by shape, each tree's programs, instructions, constants and
    # external nodes in one block. Every per-tree offset is an exclusive cumulative sum, and
    # every table one concatenation (a few numpy calls in all, not a dozen per shape).
    ordered = np.asarray([member for members in by_shape.values() for member in members], dtype=np.int64)
    tree_shapes, constant_parts = [], []
    for shape_key, members in by_shape.items():
        shape = compiler.shape(shape_key, trees[members[0]])
        tree_shapes.extend([shape] * len(members))
        constant_parts.append(compiler.constants(shape, [trees[member] for member in members]))
    n_code = np.asarray([len(shape.code) for shape in tree_shapes], dtype=np.int64)
    n_programs = np.asarray([len(shape.program_start) for shape in tree_shapes], dtype=np.int64)
    n_tree_externals = np.asarray([len(shape.external_program) for shape in tree_shapes], dtype=np.int64)
    instruction_base, program_base, external_base = (_exclusive_sums(counts)
                                                      for counts in (n_code, n_programs, n_tree_externals))
    constant_base = _exclusive_sums(np.asarray([len(shape.constant_positions) for shape in tree_shapes], dtype=np.int64))
    joined = {name: _joined([getattr(shape, name) for shape in tree_shapes]) for name in _SHAPE_TABLES}
    code = joined["code"].reshape(-1, 5).copy()
    operation = code[:, 0]
    code[:, 2] += np.where(operation == CONSTANT, np.repeat(constant_base, n_code), 0)
    code[:, 2] += np.where(operation == EXTERNAL, np.repeat(external_base, n_code), 0)
    program_tree = np.repeat(ordered, n_programs)
    program_offset = np.repeat(instruction_base, n_programs)
    local_sink = joined["program_sink"]
    tree_program = np.zeros(n_trees, dtype=np.int64)
    tree_program[ordered] = program_base  # a tree's root program is its first
    n_externals = int(n_tree_externals.sum())
    joined.update(
        code=code,
        constants=_joined(constant_parts, dtype=np.float64),
        program_start=joined["program_start"] + program_offset,
        program_stop=joined["program_stop"] + program_offset,
        program_group=groups[program_tree],
        program_sink=np.where(local_sink < 0, program_tree,
                              n_trees + 3 * np.repeat(external_base, n_programs) + local_sink),
        external_program=joined["external_program"] + np.repeat(program_base, n_tree_externals),
    )
    program_level = joined["program_level"].astype(np.int64, copy=False)
    tables = ProgramTables(
        n_inputs=len(primitive_set.variable_names),
        n_levels=int(program_level.max()) + 1 if len(program_level) else 1,
        widest=max((len(tree) for tree in trees), default=1),
        epsilon=epsilon,
        code=joined["code"].reshape(-1, 5).astype(np.int64, copy=False),
        constants=joined["constants"].astype(np.float32),
        program_start=joined["program_start"].astype(np.int64, copy=False),
        program_stop=joined["program_stop"].astype(np.int64, copy=False),
        program_root=joined["program_root"].astype(np.int64, copy=False),
        program_sink=joined["program_sink"].astype(np.int64, copy=False),
        program_level=program_level,
        tree_program=tree_program,
        external_program=joined["external_program"].astype(np.int64, copy=False),
        external_level=joined["external_level"].astype(np.int64, copy=False),
        external_name=joined["external_name"].astype(np.int64, copy=False),
        external_arguments=n_trees + 3 * np.arange(n_externals, dtype=np.int64)[:, None] + np.arange(3)[None, :],
        external_names=tuple(compiler.external_names),
        external_functions=dict(compiler.functions),
        external_flags=dict(compiler.flags),
    )
    order = np.argsort(program_level, kind="stable")
    return TreePrograms(tables, programs=order, externals=np.arange(n_externals), tree_rows=np.arange(n_trees),
                        program_group=joined["program_group"].astype(np.int64, copy=False), n_groups=n_groups)


_SHAPE_TABLES = ("code", "program_start", "program_stop", "program_root", "program_level", "program_sink",
                 "external_program", "external_level", "external_name")


def _exclusive_sums(counts: np.ndarray) -> np.ndarray:
    """Where each item's block starts when blocks of ``counts`` lie end to end."""
    sums = np.zeros(len(counts), dtype=np.int64)
    np.cumsum(counts[:-1], out=sums[1:])
    return sums


def _joined(arrays: Sequence[np.ndarray], dtype: Any = np.int64) -> np.ndarray:
    return np.concatenate(arrays) if len(arrays) else np.zeros(0, dtype=dtype)


@dataclass(frozen=True)
class _Shape:
    """The programs of every tree with one shape, with tree-local numbering.

    ``code``'s CONSTANT operands index the tree's constants and EXTERNAL operands its
    external nodes; ``program_sink`` is -1 for the tree's output (program 0) and
    ``3 * external + slot`` for an argument of one of its external nodes.
    """

    code: np.ndarray
    constant_positions: np.ndarray  # prefix position of each constant, -1 for a boolean terminal ...
    fixed_values: np.ndarray  # ... whose value is this
    program_start: np.ndarray
    program_stop: np.ndarray
    program_root: np.ndarray
    program_sink: np.ndarray
    program_level: np.ndarray
    external_program: np.ndarray
    external_level: np.ndarray
    external_name: np.ndarray


class _ShapeCompiler:
    """Works out the :class:`_Shape` of each distinct shape once, and the external primitives used."""

    def __init__(self, primitive_set: Any, codes: Mapping[str, int]) -> None:
        self.primitive_set = primitive_set
        self.codes = codes
        self.variable_column = {name: index for index, name in enumerate(primitive_set.variable_names)}
        self.external_names: list[str] = []
        self.functions: dict[str, Any] = {}
        self.flags: dict[str, tuple[bool, ...]] = {}
        self._shapes: dict[tuple[str, ...], _Shape] = {}

    def shape(self, key: tuple[str, ...], tree: Sequence[Any]) -> _Shape:
        shape = self._shapes.get(key)
        if shape is None:
            shape = self._shapes[key] = self._work_out(tree)
        return shape

    def constants(self, shape: _Shape, trees: Sequence[Sequence[Any]]) -> np.ndarray:
        """The constants of ``trees`` (all of ``shape``), tree after tree."""
        from gprl.search.interpreter import constant_value

        positions = shape.constant_positions.tolist()
        fixed = shape.fixed_values.tolist()
        column = self.variable_column
        return np.asarray([constant_value(tree[position], column) if position >= 0 else value
                           for tree in trees for position, value in zip(positions, fixed)], dtype=np.float64)

    def _external_name(self, node: Any) -> int:
        from gprl.search.interpreter import is_bool_type

        name = node.name
        if name not in self.functions:
            primitive = self.primitive_set.primitives.get(name)
            if primitive is None or not callable(getattr(primitive, "torch", None)):
                raise ValueError(
                    f"the primitive set has no torch implementation for node {name!r}; "
                    f"known: {', '.join(sorted(self.primitive_set.primitives))}."
                )
            self.external_names.append(name)
            self.functions[name] = primitive.torch
            argument_types = getattr(node, "args", None) or [float] * node.arity
            self.flags[name] = tuple(is_bool_type(kind) for kind in argument_types)
        return self.external_names.index(name)

    def _leaf(self, node: Any, position: int, constant_positions: list[int], fixed_values: list[float],
              ) -> tuple[int, int, int, int, int]:
        """A terminal's instruction: a variable's column, or the next constant (a boolean
        terminal's value fixed, a number's read from the tree)."""
        if type(node) is Constant and CONSTANT_NAME not in self.variable_column:  # a number: most leaves
            constant_positions.append(position)
            fixed_values.append(0.0)
            return (CONSTANT, position, len(constant_positions) - 1, 0, 0)
        from gprl.search.interpreter import BOOL_TERMINALS, constant_value

        value = getattr(node, "value", None)
        column = self.variable_column.get(value) if isinstance(value, str) else None
        if column is None:
            column = self.variable_column.get(node.name)
        if column is not None:
            return (VARIABLE, position, column, 0, 0)
        if node.name in BOOL_TERMINALS:
            constant_positions.append(-1)
            fixed_values.append(BOOL_TERMINALS[node.name])
        else:
            constant_value(node, self.variable_column)  # refuses a terminal that is neither
            constant_positions.append(position)
            fixed_values.append(0.0)
        return (CONSTANT, position, len(constant_positions) - 1, 0, 0)

    def _work_out(self, tree: Sequence[Any]) -> _Shape:
        single = self._single_program(tree)
        if single is not None:
            return single
        children = _children(tree)
        # Top down: where programs start and which program every node is in.
        program_of = [0] * len(tree)
        roots, sinks = [0], [-1]
        external_program, external_name, argument_programs = [], [], []
        external_at: dict[int, int] = {}
        for position, node in enumerate(tree):
            if node.arity == 0:
                continue
            if node.name in self.codes:
                for child in children[position]:
                    program_of[child] = program_of[position]
                continue
            external = len(external_program)
            external_at[position] = external
            external_program.append(program_of[position])
            external_name.append(self._external_name(node))
            argument_programs.append([])
            for slot, child in enumerate(children[position]):
                program_of[child] = len(roots)
                argument_programs[external].append(len(roots))
                roots.append(child)
                sinks.append(3 * external + slot)
        # Bottom up (reversed prefix order): each program's instructions.
        instructions: list[list[tuple[int, int, int, int, int]]] = [[] for _ in roots]
        constant_positions, fixed_values = [], []
        for position in range(len(tree) - 1, -1, -1):
            node = tree[position]
            target = instructions[program_of[position]]
            if node.arity == 0:
                target.append(self._leaf(node, position, constant_positions, fixed_values))
            elif node.name in self.codes:
                arguments = children[position]
                target.append((self.codes[node.name], position, *arguments, *[0] * (3 - len(arguments))))
            else:
                target.append((EXTERNAL, position, external_at[position], 0, 0))
        # Levels, bottom up: argument programs are numbered after the program that reads them.
        program_level = [0] * len(roots)
        external_level = [0] * len(external_program)
        reads: list[list[int]] = [[] for _ in roots]
        for external, program in enumerate(external_program):
            reads[program].append(external)
        for program in range(len(roots) - 1, -1, -1):
            for external in reads[program]:
                external_level[external] = max(program_level[p] for p in argument_programs[external])
                program_level[program] = max(program_level[program], external_level[external] + 1)
        lengths = np.asarray([len(items) for items in instructions], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        return _Shape(
            code=np.asarray([item for items in instructions for item in items], dtype=np.int64).reshape(-1, 5),
            constant_positions=np.asarray(constant_positions, dtype=np.int64),
            fixed_values=np.asarray(fixed_values, dtype=np.float64),
            program_start=starts,
            program_stop=starts + lengths,
            program_root=np.asarray(roots, dtype=np.int64),
            program_sink=np.asarray(sinks, dtype=np.int64),
            program_level=np.asarray(program_level, dtype=np.int64),
            external_program=np.asarray(external_program, dtype=np.int64),
            external_level=np.asarray(external_level, dtype=np.int64),
            external_name=np.asarray(external_name, dtype=np.int64),
        )

    def _single_program(self, tree: Sequence[Any]) -> _Shape | None:
        """The shape of a tree the kernel computes whole (no external node: one program), in one
        pass; None for a tree with an external node. The same tables as the general path
        (instructions in reversed prefix order, arguments first to last), without its top-down
        split into programs: a regression search works out some 400 new shapes a generation,
        all of this kind.
        """
        codes = self.codes
        instructions: list[int] = []  # five numbers an instruction (one array from a flat list: 4x faster)
        add = instructions.extend
        constant_positions: list[int] = []
        fixed_values: list[float] = []
        stack: list[int] = []
        pop = stack.pop
        for position in range(len(tree) - 1, -1, -1):
            node = tree[position]
            arity = node.arity
            if arity == 0:
                add(self._leaf(node, position, constant_positions, fixed_values))
            else:
                code = codes.get(node.name)
                if code is None:
                    return None  # an external node: programs of its own (_work_out)
                if len(stack) < arity:
                    _children(tree)  # raises the error that names the node
                if arity == 2:
                    first = pop()
                    add((code, position, first, pop(), 0))
                elif arity == 1:
                    add((code, position, pop(), 0, 0))
                else:
                    arguments = [pop() for _ in range(arity)]
                    add((code, position, *arguments, *[0] * (3 - arity)))
            stack.append(position)
        if len(stack) != 1:
            _children(tree)  # raises the error that names the trouble
        none = np.zeros(0, dtype=np.int64)
        return _Shape(
            code=np.fromiter(instructions, dtype=np.int64, count=len(instructions)).reshape(-1, 5),
            constant_positions=np.asarray(constant_positions, dtype=np.int64),
            fixed_values=np.asarray(fixed_values, dtype=np.float64),
            program_start=np.zeros(1, dtype=np.int64),
            program_stop=np.full(1, len(instructions) // 5, dtype=np.int64),
            program_root=np.zeros(1, dtype=np.int64),
            program_sink=np.full(1, -1, dtype=np.int64),
            program_level=np.zeros(1, dtype=np.int64),
            external_program=none,
            external_level=none,
            external_name=none,
        )


def _children(tree: Sequence[Any]) -> list[tuple[int, ...]]:
    """Positions of each node's arguments, in order; refuses a tree that is not one prefix expression."""
    children: list[tuple[int, ...]] = [()] * len(tree)
    stack: list[int] = []
    pop, push = stack.pop, stack.append
    for position in range(len(tree) - 1, -1, -1):
        arity = tree[position].arity
        if arity:
            if len(stack) < arity:
                raise ValueError(f"tree {tree} is not a valid prefix expression: {tree[position].name!r} lacks arguments.")
            # the first argument is on top of the stack (unrolled: every shape of every generation)
            children[position] = (pop(), pop()) if arity == 2 else (pop(),) if arity == 1 else tuple(
                [pop() for _ in range(arity)])
        push(position)
    if len(stack) != 1:
        raise ValueError(f"tree {tree} is not a single prefix expression ({len(stack)} roots).")
    return children
