"""Trees as small register programs, run tree by tree by a compiled CPU kernel.

The batched torch interpreter (:mod:`gprl.search.interpreter`) evaluates one node table
for the whole population: each (height, operation) block gathers its arguments, computes
and copies back. In a late paper-scale generation the table has ~2 * 10^5 distinct nodes
(10^4 policies, mostly local-search copies that differ only in their constants), so every
time step moves the whole table through memory several times. Here each tree is a program
over a few *registers* (one per node, one value per input row), and numba runs one program
at a time over all its rows while its registers (a few KiB) stay in L1: inputs are read
once and the action written once. Leaves take no pass of their own
(:mod:`gprl.search.program_kernels`).

Exactness. The kernel computes only nodes whose float32 result IEEE 754 fixes: ``add``,
``sub``, ``mul``, protected ``div``, ``abs``, ``if_then_else``, ``gt``, ``lt``, ``and_``,
``or_``, variables and constants, each as its torch form computes it (no fast-math, no
contraction: one rounding per node). Every other node (``tanh``: torch uses SLEEF's
vectorised approximation, which differs from libm's in ~0.1 % of inputs; user primitives)
is *external*: the subtrees below it run as programs of their own, its torch function is
applied to their outputs in one batch per (level, name), and the program above reads the
result. So every action is the torch interpreter's, bit for bit (NaN payloads aside),
whatever the primitive set; tests compare the two on random trees and edge values.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gprl.threads import configure_numba_layer, kernel_threads

# Operation codes. Leaves load a register; every other code computes one from up to three.
VARIABLE, CONSTANT, EXTERNAL = 0, 1, 2
ADD, SUB, MUL, DIV, ABS, IF, GT, LT, AND, OR, TANH = range(3, 14)  # TANH: only with kernel_tanh (not torch-exact)
# The kernel's tanh (kernel_tanh only): a rational minimax form, tanh(x) ≈ x P(x²) / Q(x²), with
# the coefficients of Eigen's float tanh; 8 ns per value here against 44 for libm's tanhf.
TANH_P = np.array([4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05, 5.12229709037114e-08,
                   -8.60467152213735e-11, 2.00018790482477e-13, -2.76076847742355e-16], dtype=np.float32)
TANH_Q = np.array([4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06],
                  dtype=np.float32)
TANH_CLIP, TANH_LINEAR = np.float32(7.90531110763549805), np.float32(0.0004)
TASKS = 64  # groups of programs handed to the threads; each allocates its registers once
_NO_TARGETS, _NO_TOTALS, _NO_FINITE = np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.bool_)  # no losses


def available() -> bool:
    """Whether the kernel can run (numba installed)."""
    return importlib.util.find_spec("numba") is not None


def checked_slabs(inputs: torch.Tensor, n_groups: int, n_inputs: int) -> torch.Tensor:
    """Population inputs as ``(n_groups, n_rows, n_inputs)`` (a 2-D array is one slab), or a clear error."""
    received = tuple(inputs.shape)
    if inputs.dim() == 2:
        inputs = inputs.unsqueeze(0)
    if inputs.dim() != 3 or inputs.shape[0] != n_groups or inputs.shape[2] != n_inputs:
        raise ValueError(
            f"inputs must have shape ({n_groups}, n_rows, {n_inputs})"
            + (f" or (n_rows, {n_inputs})" if n_groups == 1 else "")
            + f", got {received}."
        )
    return inputs


@dataclass(frozen=True)
class _ExternalBlock:
    """External nodes of one level and name: one torch call computes them all."""

    function: Any
    nodes: torch.Tensor  # external ids
    arguments: tuple[torch.Tensor, ...]  # per argument: the sink row of each node's argument
    boolean_arguments: tuple[bool, ...]


class TreePrograms:
    """Many trees compiled to register programs; :meth:`evaluate` runs them all on the CPU.

    Same interface as :class:`~gprl.search.interpreter.CompiledPopulation` (``evaluate``,
    ``subset``, ``n_trees``, ``n_groups``). Build it with
    :func:`~gprl.search.interpreter.compile_population`, which picks it on the CPU
    (:mod:`gprl.search.program_compiler` turns the trees into its tables).

    Every program writes one row of the *sink*: rows ``0 .. n_compiled_trees - 1`` are the
    trees' outputs, later rows the arguments of external nodes.
    """

    def __init__(self, tables: ProgramTables, *, programs: np.ndarray, externals: np.ndarray, tree_rows: np.ndarray,
                 program_group: np.ndarray, n_groups: int) -> None:
        self.tables = tables
        self.programs = programs  # ids of the programs to run, ordered by level
        self.externals = externals  # ids of the external nodes to compute
        self.tree_rows = tree_rows  # sink row of each output tree, in output order
        self.program_group = program_group  # input slab per program (all programs, by id)
        self.n_groups = n_groups
        self.n_trees = len(tree_rows)
        self.n_inputs = tables.n_inputs
        levels = tables.program_level[programs]
        self._level_stops = np.searchsorted(levels, np.arange(tables.n_levels), side="right")
        self._blocks = self._external_blocks()
        self._tree_rows = torch.as_tensor(tree_rows, dtype=torch.long)
        self._used_inputs: np.ndarray | None = None
        self._reads: tuple[np.ndarray, np.ndarray] | None = None  # (program, input column) per variable leaf
        self._inputs_by_group: tuple[np.ndarray, np.ndarray] | None = None
        # Output tree i is tree i % (n_trees / n_groups) of its group (outputs are slab-major).
        self._output_rows = np.ascontiguousarray(tree_rows, dtype=np.int64)
        self._output_groups = np.ascontiguousarray(program_group[tables.tree_program[tree_rows]], dtype=np.int64)

    def _external_blocks(self) -> list[list[_ExternalBlock]]:
        tables = self.tables
        per_level: list[list[_ExternalBlock]] = [[] for _ in range(tables.n_levels)]
        ids = self.externals
        for level in range(tables.n_levels):
            at_level = ids[tables.external_level[ids] == level]
            for name_id in np.unique(tables.external_name[at_level]):
                nodes = at_level[tables.external_name[at_level] == name_id]
                name = tables.external_names[name_id]
                arity = len(tables.external_flags[name])
                per_level[level].append(_ExternalBlock(
                    tables.external_functions[name],
                    torch.as_tensor(nodes, dtype=torch.long),
                    tuple(torch.as_tensor(tables.external_arguments[nodes, j], dtype=torch.long) for j in range(arity)),
                    tables.external_flags[name],
                ))
        return per_level

    def evaluate(self, inputs: torch.Tensor) -> torch.Tensor:
        """Every tree's output for every input row, ``(n_trees, n_rows)`` float32.

        Args:
            inputs: ``(n_rows, n_inputs)`` when all trees share their inputs, or
                ``(n_groups, n_rows, n_inputs)`` where each tree reads the slab of its group.
        """
        inputs = checked_slabs(inputs, self.n_groups, self.n_inputs)
        n_groups, n_rows = int(inputs.shape[0]), int(inputs.shape[1])
        rows = inputs.detach().to(device="cpu", dtype=torch.float32).reshape(n_groups * n_rows, self.n_inputs)
        starts = np.arange(n_groups, dtype=np.int64) * n_rows
        sink = self._run(rows.contiguous().numpy(), starts, np.full(n_groups, n_rows, dtype=np.int64), n_rows)
        return sink.index_select(0, self._tree_rows)

    def evaluate_segments(self, inputs: torch.Tensor | np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """The trees' outputs where group ``g`` reads only rows ``starts[g] : starts[g] + counts[g]``.

        The rows of a rollout whose live rows are stored policy by policy
        (:mod:`gprl.search.segment_rollout`): no work on rows that have finished.

        Args:
            inputs: ``(n_rows, n_inputs)``; the groups' segments cover every row once. A
                float32 numpy array is read in place, whatever its strides (a transposed
                column-major array, say, in which only :attr:`used_inputs` are filled).
            starts, counts: ``(n_groups,)`` int64.

        Returns:
            ``(n_rows, n_trees // n_groups)`` float32: row ``starts[g] + r`` holds the
            outputs of group ``g``'s trees, in their order, at its ``r``-th row.
        """
        if inputs.ndim != 2 or inputs.shape[1] != self.n_inputs or self.n_trees % max(self.n_groups, 1):
            raise ValueError(f"inputs must have shape (n_rows, {self.n_inputs}) and every group as many trees; "
                             f"got {tuple(inputs.shape)} for {self.n_trees} trees in {self.n_groups} groups.")
        starts = np.ascontiguousarray(starts, dtype=np.int64)
        counts = np.ascontiguousarray(counts, dtype=np.int64)
        if isinstance(inputs, np.ndarray) and inputs.dtype == np.float32:
            rows = inputs
        else:
            rows = torch.as_tensor(inputs).detach().to(device="cpu", dtype=torch.float32).contiguous().numpy()
        width = int(counts.max()) if len(counts) else 0
        outputs = np.empty((len(rows), self.n_trees // max(self.n_groups, 1)), dtype=np.float32)
        if width and len(self.programs):
            sink = self._run(rows, starts, counts, width)
            from gprl.search.program_kernels import scatter_kernel

            scatter_kernel()(sink.numpy(), self._output_rows, self._output_groups, starts, counts, outputs)
        return outputs

    @property
    def used_inputs(self) -> np.ndarray:
        """The input columns some tree reads (sorted): a rollout need build no others."""
        if self._used_inputs is None:
            code = self.tables.code
            self._used_inputs = np.unique(code[code[:, 0] == VARIABLE, 2]).astype(np.int64)
        return self._used_inputs

    def used_inputs_by_group(self) -> tuple[np.ndarray, np.ndarray]:
        """The input columns each slab's trees read, as ``(offsets, columns)``: slab ``g`` reads
        ``columns[offsets[g]:offsets[g + 1]]`` (sorted). A rollout need build no others for its
        rows: an IB policy reads a handful of the 180 lagged variables its population uses."""
        if self._inputs_by_group is None:
            programs, columns = self._variable_reads()
            groups = self.program_group[programs]
            read = groups >= 0
            keys = np.unique(groups[read] * self.n_inputs + columns[read])
            offsets = np.zeros(self.n_groups + 1, dtype=np.int64)
            np.cumsum(np.bincount(keys // self.n_inputs, minlength=self.n_groups), out=offsets[1:])
            self._inputs_by_group = (offsets, (keys % self.n_inputs).astype(np.int64))
        return self._inputs_by_group

    def _variable_reads(self) -> tuple[np.ndarray, np.ndarray]:
        """Program and input column of every variable leaf in the shared tables."""
        if self._reads is None:
            tables = self.tables
            lengths = tables.program_stop - tables.program_start
            owner = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
            within = np.arange(len(owner), dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
            instructions = tables.program_start[owner] + within
            leaf = tables.code[instructions, 0] == VARIABLE
            self._reads = (owner[leaf], tables.code[instructions[leaf], 2].astype(np.int64))
        return self._reads

    def add_losses(self, inputs: np.ndarray, targets: np.ndarray, *, low: float, high: float, absolute: bool,
                   totals: np.ndarray, finite: np.ndarray, skip: np.ndarray | None = None) -> None:
        """Add each tree's loss over the rows to ``totals``, without storing its outputs.

        The loss of a row is ``|clip(y, low, high) - target|`` (``absolute``) or its square,
        summed in float64 in ``LOSS_LANES`` interleaved lanes
        (:func:`~gprl.search.program_kernels.loss_helpers`); ``finite[t]`` becomes False where
        tree ``t``'s output is not finite. One group, all trees (not a subset).

        Args:
            inputs: ``(n_rows, n_inputs)`` float32; ``targets``: ``(n_rows,)`` float64.
            totals, finite: ``(n_trees,)`` float64 and bool, updated in place.
            skip: ``(n_trees,)`` bool or None: trees whose loss is no longer wanted (a pruned
                local-search copy); their programs are not run where no tree has an external
                node (``totals`` and ``finite`` of a skipped tree are then left as they were).
        """
        if self.n_groups != 1 or len(self.tree_rows) != len(self.tables.tree_program):
            raise ValueError("add_losses needs the trees of one input group, all of them (not a subset).")
        rows = np.ascontiguousarray(inputs, dtype=np.float32)
        loss = (np.ascontiguousarray(targets, dtype=np.float64), np.float64(low), np.float64(high), bool(absolute),
                totals, finite)
        n_rows = len(rows)
        programs = None
        if skip is not None and skip.any() and self.tables.n_externals == 0:
            # Without externals every program is a whole tree and writes its tree's sink row.
            programs = self.programs[~skip[self.tables.program_sink[self.programs]]]
        self._run(rows, np.zeros(1, dtype=np.int64), np.full(1, n_rows, dtype=np.int64), n_rows, loss=loss,
                  programs=programs)

    def _run(self, rows: np.ndarray, starts: np.ndarray, counts: np.ndarray, width: int,
             loss: tuple[Any, ...] | None = None, programs: np.ndarray | None = None) -> torch.Tensor:
        """Run every program on its group's rows; the sink, ``(n_sink_rows, width)``.

        A group with fewer than ``width`` rows leaves the rest of its sink rows unset; an
        external's torch function computes on them too (elementwise, its results unread).
        With ``loss`` (``add_losses``' arguments), the trees' rows of the sink stay unset.
        ``programs``: run only these (a population without externals: one level).
        """
        import numba

        from gprl.search.program_kernels import program_kernel

        tables = self.tables
        level_stops = self._level_stops
        if programs is None:
            programs = self.programs
        else:
            level_stops = np.full(len(level_stops), len(programs), dtype=np.int64)
        sink = torch.empty(tables.n_sink_rows, width, dtype=torch.float32)
        values = torch.empty(tables.n_externals, width, dtype=torch.float32)
        if width and len(programs):
            configure_numba_layer()
            numba.set_num_threads(max(1, min(kernel_threads(), numba.config.NUMBA_NUM_THREADS)))
            kernel = program_kernel()
            if loss is None:  # no tree's output is a loss: every sink row is stored
                loss = (_NO_TARGETS, np.float64(0.0), np.float64(0.0), False, _NO_TOTALS, _NO_FINITE)
            start = 0
            for level, stop in enumerate(level_stops):
                if stop > start:
                    kernel(rows, starts, counts, tables.code, tables.constants, tables.program_start,
                           tables.program_stop, tables.program_root, tables.program_sink, self.program_group,
                           programs[start:stop], tables.widest, np.float32(tables.epsilon),
                           values.numpy(), sink.numpy(), *loss)
                start = stop
                for block in self._blocks[level]:
                    arguments = [sink.index_select(0, argument_rows) for argument_rows in block.arguments]
                    arguments = [value != 0 if is_bool else value
                                 for value, is_bool in zip(arguments, block.boolean_arguments)]
                    result = torch.empty(len(block.nodes), width, dtype=torch.float32)
                    result.copy_(block.function(*arguments))  # bools become 0/1, scalars broadcast
                    values.index_copy_(0, block.nodes, result)
        return sink

    def subset(self, groups: Sequence[int] | np.ndarray) -> TreePrograms:
        """The trees of input slabs ``groups`` only (slab ``groups[j]`` becomes slab ``j``).

        Cheap: index arrays only; the programs are not rebuilt.
        """
        groups = np.asarray(groups, dtype=np.int64)
        tables = self.tables
        new_group = np.full(self.n_groups, -1, dtype=np.int64)
        new_group[groups] = np.arange(len(groups))
        program_group = np.where(self.program_group >= 0, new_group[np.maximum(self.program_group, 0)], -1)
        programs = self.programs[program_group[self.programs] >= 0]
        externals = self.externals[program_group[tables.external_program[self.externals]] >= 0]
        # Output trees in the order the node-table interpreter uses: by new slab, stable.
        tree_slab = program_group[tables.tree_program[self.tree_rows]]
        kept = np.flatnonzero(tree_slab >= 0)
        kept = kept[np.argsort(tree_slab[kept], kind="stable")]
        subset = TreePrograms(tables, programs=programs, externals=externals, tree_rows=self.tree_rows[kept],
                              program_group=program_group, n_groups=len(groups))
        subset._used_inputs = self._used_inputs  # of the shared tables: a subset reads no others
        subset._reads = self._reads
        return subset


@dataclass(frozen=True)
class ProgramTables:
    """The compiled programs of a population (shared, never changed, by its subsets); built by
    :func:`gprl.search.program_compiler.compile_programs`."""

    n_inputs: int
    n_levels: int
    widest: int  # registers of the largest tree
    epsilon: float
    code: np.ndarray  # (n_instructions, 5) int64: operation, target, a, b, c
    constants: np.ndarray  # float32
    program_start: np.ndarray  # per program: its instructions ...
    program_stop: np.ndarray
    program_root: np.ndarray  # ... the register it outputs ...
    program_sink: np.ndarray  # ... and the sink row it writes
    program_level: np.ndarray
    tree_program: np.ndarray  # per compiled tree (= its sink row): its root program
    external_program: np.ndarray  # per external node: the program that reads it
    external_level: np.ndarray  # when it can be computed (its arguments' programs have run)
    external_name: np.ndarray  # index into external_names
    external_arguments: np.ndarray  # (n_externals, 3): sink rows of its arguments
    external_names: tuple[str, ...]
    external_functions: Mapping[str, Any]
    external_flags: Mapping[str, tuple[bool, ...]]

    @property
    def n_sink_rows(self) -> int:
        return len(self.tree_program) + 3 * len(self.external_program)

    @property
    def n_externals(self) -> int:
        return len(self.external_program)
