"""Evaluate a whole population of GP trees at once with a few batched torch operations.

Calling ``deap.gp.compile`` once per tree and once per state costs Python overhead for
every node of every tree on every row. Fitness evaluation at paper scale (1000 trees,
1000 start states, 100 steps) needs about 10^9 node evaluations, so instead every tree's
nodes go into one global node table and each *(height, operation)* pair becomes a single
tensor operation that serves all trees at once:

* the value buffer has one row per distinct node and one column per input row;
* leaves (variables, constants) come first;
* nodes of height 1, 2, ... follow; all nodes of one height that share an operation
  occupy a contiguous block of buffer rows, so one ``index_select`` per argument and one
  call of the primitive's ``torch`` callable fill the whole block (an argument that is a
  constant in every node of the block enters as a broadcast column instead);
* booleans live in the same float buffer as 0/1 and are converted around bool ops.

Identical subtrees that read the same inputs are stored once (hash-consing), so duplicate
trees cost nothing extra when the trees share their inputs.

Nothing here imports DEAP: a tree is any sequence of nodes in prefix order with ``name``,
``arity``, ``value`` (terminals) and ``args`` (argument types of typed primitives);
``deap.gp.PrimitiveTree`` is one.
"""

from __future__ import annotations

import math

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
import torch

from gprl.search import programs
from gprl.search.program_compiler import ShapeMemo, compile_programs
from gprl.search.programs import TreePrograms

BOOL_TERMINALS = {"true": 1.0, "false": 0.0}
SHARED = -1  # slot group of nodes that read no input (constants and their combinations)


class PrimitiveSetLike(Protocol):
    """What the interpreter needs from ``gprl.gp.primitive_set.PolicyPrimitiveSet``."""

    variable_names: Sequence[str]
    primitives: Mapping[str, Any]  # name -> object with a ``torch`` callable


@dataclass(frozen=True)
class _BlockLayout:
    """Nodes of one height and operation: buffer rows, in order, after all earlier blocks."""

    name: str
    function: Callable[..., torch.Tensor]
    child_slots: np.ndarray  # (n_nodes, arity) int64
    boolean_arguments: tuple[bool, ...]


@dataclass(frozen=True)
class _Layout:
    """The node table in numpy: everything needed to build (or subset) a population."""

    n_inputs: int
    n_groups: int
    variable_group: np.ndarray  # per variable slot: input slab ...
    variable_column: np.ndarray  # ... and column
    constant_values: np.ndarray  # per constant slot
    blocks: tuple[_BlockLayout, ...]
    slot_group: np.ndarray  # per slot: input slab it depends on, or SHARED
    root_slots: np.ndarray  # per tree
    tree_group: np.ndarray  # per tree

    @property
    def n_leaves(self) -> int:
        return len(self.variable_group) + len(self.constant_values)

    @property
    def n_slots(self) -> int:
        return len(self.slot_group)


class CompiledPopulation:
    """Many trees compiled into one node table; evaluate them all with :meth:`evaluate`.

    Build it with :func:`compile_population`. Tree ``t`` reads input slab ``input_index[t]``;
    when every tree shares one slab (the default) identical trees are evaluated once.
    """

    def __init__(self, layout: _Layout, *, dtype: torch.dtype, device: torch.device) -> None:
        self.layout = layout
        self.dtype = dtype
        self.device = device
        self.n_trees = len(layout.root_slots)
        self.n_inputs = layout.n_inputs
        self.n_groups = layout.n_groups
        self.n_slots = layout.n_slots
        n_variables, n_leaves = len(layout.variable_group), layout.n_leaves
        self._n_variables = n_variables
        self._variable_inputs = torch.as_tensor(
            layout.variable_group * layout.n_inputs + layout.variable_column, dtype=torch.long, device=device
        )
        self._constant_values = torch.as_tensor(layout.constant_values, dtype=dtype, device=device)
        self._root_slots = torch.as_tensor(layout.root_slots, dtype=torch.long, device=device)
        self._blocks = []
        gathered = [layout.root_slots]
        start = n_leaves
        for block in layout.blocks:
            arguments = []
            for column in block.child_slots.T:
                if ((column >= n_variables) & (column < n_leaves)).all():
                    # Every node takes a constant here: a broadcast column, no gather.
                    values = layout.constant_values[column - n_variables]
                    arguments.append((None, torch.as_tensor(values, dtype=dtype, device=device).unsqueeze(1)))
                else:
                    gathered.append(column)
                    arguments.append((torch.as_tensor(np.ascontiguousarray(column), device=device), None))
            stop = start + len(block.child_slots)
            self._blocks.append((block.function, start, stop, arguments, block.boolean_arguments))
            start = stop
        # Constant rows are written into the buffer only if something gathers them.
        self._constants_gathered = any(((slots >= n_variables) & (slots < n_leaves)).any() for slots in gathered)
        self._storage = torch.empty(0, dtype=dtype, device=device)

    @property
    def n_operations(self) -> int:
        """How many batched primitive calls one evaluation makes."""
        return len(self._blocks)

    def evaluate(self, inputs: torch.Tensor, *, max_elements: int = 2**25) -> torch.Tensor:
        """Return every tree's output for every input row, shape ``(n_trees, n_rows)``.

        Args:
            inputs: ``(n_rows, n_inputs)`` when all trees share their inputs, or
                ``(n_groups, n_rows, n_inputs)`` where tree ``t`` reads slab ``input_index[t]``.
                Column ``j`` is ``primitive_set.variable_names[j]``.
            max_elements: the value buffer holds at most this many numbers; more rows are
                evaluated in column chunks.
        """
        inputs = programs.checked_slabs(inputs, self.n_groups, self.n_inputs)
        n_rows = inputs.shape[1]
        # (groups, rows, inputs) -> (groups * inputs, rows): each variable node is one row gather.
        columns = inputs.to(device=self.device, dtype=self.dtype).permute(0, 2, 1).reshape(-1, n_rows)
        chunk = max(1, max_elements // max(self.n_slots, 1))
        if n_rows <= chunk:
            return self._evaluate_columns(columns)
        parts = [self._evaluate_columns(columns[:, start : start + chunk]) for start in range(0, n_rows, chunk)]
        return torch.cat(parts, dim=1)

    def subset(self, groups: Sequence[int] | np.ndarray) -> CompiledPopulation:
        """The trees of input slabs ``groups`` only (slab ``groups[j]`` becomes slab ``j``).

        Cheap (numpy over the node table, no tree is parsed again), for dropping finished
        rollouts from a running population.
        """
        groups = np.asarray(groups, dtype=np.int64)
        layout = self.layout
        new_group = np.full(layout.n_groups, -2, dtype=np.int64)
        new_group[groups] = np.arange(len(groups))
        mapped = np.where(layout.slot_group == SHARED, SHARED, new_group[np.maximum(layout.slot_group, 0)])
        keep = mapped != -2
        new_slot = np.cumsum(keep) - 1
        n_variables = len(layout.variable_group)
        keep_variables, keep_constants = keep[:n_variables], keep[n_variables : layout.n_leaves]
        blocks, offset = [], layout.n_leaves
        for block in layout.blocks:
            kept = keep[offset : offset + len(block.child_slots)]
            offset += len(block.child_slots)
            if kept.any():
                blocks.append(replace(block, child_slots=new_slot[block.child_slots[kept]]))
        tree_new_group = new_group[layout.tree_group]
        trees = np.flatnonzero(tree_new_group >= 0)
        trees = trees[np.argsort(tree_new_group[trees], kind="stable")]
        subset = _Layout(
            n_inputs=layout.n_inputs,
            n_groups=len(groups),
            variable_group=new_group[layout.variable_group[keep_variables]],
            variable_column=layout.variable_column[keep_variables],
            constant_values=layout.constant_values[keep_constants],
            blocks=tuple(blocks),
            slot_group=mapped[keep],
            root_slots=new_slot[layout.root_slots[trees]],
            tree_group=tree_new_group[trees],
        )
        return CompiledPopulation(subset, dtype=self.dtype, device=self.device)

    def _buffer(self, n_rows: int) -> torch.Tensor:
        size = self.n_slots * n_rows
        if self._storage.numel() < size:
            self._storage = torch.empty(size, dtype=self.dtype, device=self.device)
        return self._storage[:size].view(self.n_slots, n_rows)

    def _evaluate_columns(self, columns: torch.Tensor) -> torch.Tensor:
        n_rows = columns.shape[1]
        buffer = self._buffer(n_rows)
        n_variables = self._n_variables
        if n_variables:
            torch.index_select(columns, 0, self._variable_inputs, out=buffer[:n_variables])
        if self._constants_gathered:
            buffer[n_variables : n_variables + len(self._constant_values)] = self._constant_values.unsqueeze(1)
        for function, start, stop, arguments, boolean_arguments in self._blocks:
            values = []
            for (children, constant), is_bool in zip(arguments, boolean_arguments):
                # Constants enter as expanded views: the primitive still sees its full shape.
                value = buffer.index_select(0, children) if constant is None else constant.expand(-1, n_rows)
                values.append(value != 0 if is_bool else value)
            # copy_ turns bool results into 0/1 and broadcasts scalar-shaped results.
            buffer[start:stop].copy_(function(*values))
        return buffer.index_select(0, self._root_slots)


def is_bool_type(kind: Any) -> bool:
    """Whether a DEAP argument type is ``bool`` (booleans live in the float buffer as 0/1)."""
    return kind is bool or getattr(kind, "__name__", None) == "bool"


@dataclass(frozen=True)
class _Recipe:
    """How to intern a tree of one *shape* (its node names in prefix order), worked out once.

    Local-search copies of a policy differ only in their constants, so a generation's
    ten thousand copies share about a hundred shapes: everything that depends on the shape
    alone (which leaf is which variable, each operation's children, height and whether it
    reads an input) is computed for the first tree of a shape and replayed for the others.
    """

    variables: tuple[tuple[int, int], ...]  # (prefix position, input column)
    constants: tuple[int, ...]  # positions of numeric constants (their values differ per tree)
    fixed: tuple[tuple[int, float], ...]  # (position, value) of boolean terminals
    # In evaluation order: (position, name, child positions, boolean flags, height, reads an input).
    operations: tuple[tuple[int, str, tuple[int, ...], tuple[bool, ...], int, bool], ...]


class _TableBuilder:
    """Hash-conses the nodes of many trees into one table of distinct nodes."""

    def __init__(self, primitive_set: PrimitiveSetLike) -> None:
        self.variable_column = {name: index for index, name in enumerate(primitive_set.variable_names)}
        self.node_of_key: dict[tuple, int] = {}
        self.keys: list[tuple] = []
        self.heights: list[int] = []
        self.groups: list[int] = []
        # Per distinct node: None for leaves, else (name, children, boolean argument flags).
        self.operations: list[tuple[str, tuple[int, ...], tuple[bool, ...]] | None] = []
        self._recipes: dict[tuple[str, ...], _Recipe] = {}

    def _intern(self, key: tuple, height: int, group: int, operation: tuple | None) -> int:
        node = self.node_of_key.get(key)
        if node is None:
            node = len(self.keys)
            self.node_of_key[key] = node
            self.keys.append(key)
            self.heights.append(height)
            self.groups.append(group)
            self.operations.append(operation)
        return node

    def add_tree(self, tree: Sequence[Any], group: int) -> int:
        """Intern every node of ``tree`` (prefix order); return the root's node id."""
        shape = tuple(node.name for node in tree)
        recipe = self._recipes.get(shape)
        if recipe is None:
            recipe = self._recipes[shape] = self._recipe(tree)
        intern = self._intern
        ids: list[int] = [0] * len(shape)
        for position, column in recipe.variables:
            ids[position] = intern(("variable", group, column), 0, group, None)
        for position in recipe.constants:
            value = constant_value(tree[position], self.variable_column)
            # -0.0 == 0.0 (and hashes alike), yet x + -0.0 and x + 0.0 differ at x = -0.0: keep the sign
            ids[position] = intern(("constant", value, math.copysign(1.0, value)), 0, SHARED, None)
        for position, value in recipe.fixed:
            ids[position] = intern(("constant", value, 1.0), 0, SHARED, None)
        for position, name, child_positions, flags, height, reads_input in recipe.operations:
            children = tuple([ids[child] for child in child_positions])
            ids[position] = intern(("operation", name, children), height, group if reads_input else SHARED,
                                   (name, children, flags))
        return ids[0]

    def _recipe(self, tree: Sequence[Any]) -> _Recipe:
        """Classify the leaves of ``tree`` and order its operations; check it is one prefix expression."""
        variables, constants, fixed, operations = [], [], [], []
        stack: list[tuple[int, int, bool]] = []  # (position, height, reads an input)
        for position in range(len(tree) - 1, -1, -1):
            node = tree[position]
            arity = node.arity
            if arity == 0:
                value = getattr(node, "value", None)
                column = self.variable_column.get(value) if isinstance(value, str) else None
                if column is None:
                    column = self.variable_column.get(node.name)
                if column is not None:
                    variables.append((position, column))
                elif node.name in BOOL_TERMINALS:
                    fixed.append((position, BOOL_TERMINALS[node.name]))
                else:
                    constant_value(node, self.variable_column)  # raises for a terminal that is neither
                    constants.append(position)
                stack.append((position, 0, column is not None))
                continue
            if len(stack) < arity:
                raise ValueError(f"tree {tree} is not a valid prefix expression: {node.name!r} lacks arguments.")
            children = [stack.pop() for _ in range(arity)]
            argument_types = getattr(node, "args", None) or [float] * arity
            flags = tuple(is_bool_type(kind) for kind in argument_types)
            height = 1 + max(child[1] for child in children)
            reads_input = any(child[2] for child in children)  # else SHARED: constants only
            operations.append((position, node.name, tuple(child[0] for child in children), flags, height, reads_input))
            stack.append((position, height, reads_input))
        if len(stack) != 1:
            raise ValueError(f"tree {tree} is not a single prefix expression ({len(stack)} roots).")
        return _Recipe(tuple(variables), tuple(constants), tuple(fixed), tuple(operations))


def constant_value(node: Any, variable_column: Mapping[str, int]) -> float:
    """A constant leaf's value; a terminal that is neither a variable nor a number is refused."""
    value = getattr(node, "value", None)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"terminal {node.name!r} (value {value!r}) is neither a variable of the primitive "
            f"set ({', '.join(variable_column)}) nor a numeric constant; add it to "
            "variable_names or give it a float value."
        ) from None


def compile_population(
    trees: Sequence[Sequence[Any]],
    primitive_set: PrimitiveSetLike,
    *,
    input_index: Sequence[int] | np.ndarray | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
    backend: str = "auto",
    kernel_tanh: bool = False,
    shapes: ShapeMemo | None = None,
) -> CompiledPopulation | TreePrograms:
    """Compile ``trees`` into one :class:`CompiledPopulation`, or :class:`~gprl.search.programs.TreePrograms`.

    Args:
        trees: prefix-ordered trees (``deap.gp.PrimitiveTree`` or any sequence of nodes
            with ``name``, ``arity``, ``value`` and, for typed primitives, ``args``).
        primitive_set: supplies ``variable_names`` (the input columns) and
            ``primitives[name].torch`` for every operation in the trees.
        input_index: which input slab each tree reads (``evaluate`` then takes
            ``(n_groups, n_rows, n_inputs)``); ``None`` means all trees share one.
        dtype: float32 by default; float64 for reference checks.
        device: where the buffer lives (a world model's ``device``).
        backend: ``"auto"``: on the CPU in float32 with numba installed, register programs
            (:mod:`gprl.search.programs`: the same values bit for bit, several times faster
            on large populations), else this module's node table; ``"torch"``: the node
            table; ``"programs"``: the programs, or an error where they cannot run.
        kernel_tanh: with the programs, compute ``tanh`` in the kernel (the C library's
            ``tanhf``, within an ulp of torch's but not bit for bit) instead of as a batched
            torch call: for fitness functions that need no torch-exact values (regression).
        shapes: with the programs, a :class:`~gprl.search.program_compiler.ShapeMemo` that
            keeps the trees' shapes for the next call (a search's next generation).

    Raises:
        ValueError: a tree uses a name the primitive set does not define.
    """
    device = torch.device(device) if device is not None else torch.device("cpu")
    if input_index is None:
        groups = np.zeros(len(trees), dtype=np.int64)
    else:
        groups = np.asarray(input_index, dtype=np.int64)
        if groups.shape != (len(trees),) or (len(groups) and groups.min() < 0):
            raise ValueError(
                f"input_index must hold one non-negative slab index per tree ({len(trees)}), "
                f"got shape {groups.shape}."
            )
    n_groups = int(groups.max()) + 1 if len(groups) else 1
    if _programs_backend(backend, dtype, device):
        return compile_programs(trees, groups, primitive_set, n_groups=n_groups, kernel_tanh=kernel_tanh,
                                shapes=shapes)
    builder = _TableBuilder(primitive_set)
    roots = [builder.add_tree(tree, int(group)) for tree, group in zip(trees, groups.tolist())]
    layout = _layout(builder, np.asarray(roots, dtype=np.int64), groups, primitive_set, n_groups)
    return CompiledPopulation(layout, dtype=dtype, device=device)


BACKENDS = ("auto", "torch", "programs")


def _programs_backend(backend: str, dtype: torch.dtype, device: torch.device) -> bool:
    """Whether trees go to the program kernel (where they can run there exactly)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}.")
    if backend == "torch":
        return False
    usable = device.type == "cpu" and dtype == torch.float32 and programs.available()
    if backend == "programs" and not usable:
        raise ValueError(f"the program kernel needs numba, the CPU and float32; got {device}, {dtype}.")
    return usable


def _layout(
    builder: _TableBuilder,
    roots: np.ndarray,
    tree_group: np.ndarray,
    primitive_set: PrimitiveSetLike,
    n_groups: int,
) -> _Layout:
    """Order the distinct nodes into buffer slots: variables, constants, then operation blocks."""
    variables = [node for node, key in enumerate(builder.keys) if key[0] == "variable"]
    constants = [node for node, key in enumerate(builder.keys) if key[0] == "constant"]
    by_block: dict[tuple[int, str], list[int]] = {}
    for node, operation in enumerate(builder.operations):
        if operation is not None:
            by_block.setdefault((builder.heights[node], operation[0]), []).append(node)
    order = variables + constants
    block_keys = sorted(by_block)
    for key in block_keys:
        order.extend(by_block[key])
    order_array = np.asarray(order, dtype=np.int64)
    slot = np.empty(len(order), dtype=np.int64)
    slot[order_array] = np.arange(len(order))

    blocks = []
    for height, name in block_keys:
        nodes = by_block[(height, name)]
        primitive = primitive_set.primitives.get(name)
        if primitive is None or not callable(getattr(primitive, "torch", None)):
            raise ValueError(
                f"the primitive set has no torch implementation for node {name!r}; "
                f"known: {', '.join(sorted(primitive_set.primitives))}."
            )
        child_slots = slot[np.asarray([builder.operations[node][1] for node in nodes], dtype=np.int64)]
        blocks.append(_BlockLayout(name, primitive.torch, child_slots, builder.operations[nodes[0]][2]))

    return _Layout(
        n_inputs=len(primitive_set.variable_names),
        n_groups=n_groups,
        variable_group=np.asarray([builder.keys[node][1] for node in variables], dtype=np.int64),
        variable_column=np.asarray([builder.keys[node][2] for node in variables], dtype=np.int64),
        constant_values=np.asarray([builder.keys[node][1] for node in constants], dtype=np.float64),
        blocks=tuple(blocks),
        slot_group=np.asarray(builder.groups, dtype=np.int64)[order_array] if order else np.zeros(0, np.int64),
        root_slots=slot[roots] if len(roots) else np.zeros(0, dtype=np.int64),
        tree_group=tree_group,
    )
