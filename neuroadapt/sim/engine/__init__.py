"""The stepping engine of the closed loop: one functional step, run eagerly or compiled.

:class:`StepProgram` holds everything one integration step of a :class:`~neuroadapt.sim.ClosedLoop`
does — block outputs, ZOH sampling, the per-member delay ring buffer, every RK4 stage,
exact updates, discrete updates, the divergence guard (freeze + step + reason code) and
the metric accumulators — as a pure function ``carry -> carry`` of tensors.  The same
Python code serves both engines:

* **eager** (the reference): the step is called in a Python loop with the step index
  ``k`` as a Python ``int``; sampling and record instants are Python branches.
* **compiled**: the step is traced once with ``k`` as a 0-d tensor (every branch on
  ``k`` becomes a tensor select, so nothing recompiles per step), the block tensors it
  reads are lifted to graph inputs, constant sub-expressions are folded, small matrix
  products are rewritten as fusable reductions, and the traced step is run inside
  ``torch._higher_order_ops.while_loop`` under ``torch.compile`` (inductor).  One
  compiled call advances a whole chunk of steps (from one record instant to the
  next, at most ``chunk_steps``); on CPU inductor's C++ wrapper runs the loop itself,
  so there is no Python between steps.

Caches
------
In one process, a compiled chunk is reused for every run whose traced step has the
same graph and the same input shapes, dtypes and devices (block values are inputs,
so changing a gain or an initial condition does not recompile).  Across processes,
torch.compile's own caches apply: the AOTAutograd and Inductor FX-graph caches and the
compiled C++ kernels under ``torch._inductor`` 's cache directory (by default
``/tmp/torchinductor_<user>``); a warm start then costs the trace and the cache lookup
only.  :func:`compile_cache_info` reports where they live.

What compiles
-------------
A block compiles when its ``output``/``derivative``/``discrete_update``/``exact_update``
are tensor operations whose control flow does not depend on tensor *values*.  A Python
branch on a tensor value or ``.item()`` stops the trace; the loop then falls back to
the eager engine with one warning (see :func:`warn_once`).  ``discrete_update`` is
evaluated at every step in the compiled engine and selected at the sample instants,
so it must be a pure function of its argumen

Modules
-------
:mod:`~neuroadapt.sim.engine.carry`
    :class:`Carry`, the typed loop state, and :class:`Packer`, its packing into pools.
:mod:`~neuroadapt.sim.engine.program`
    :class:`RunPlan` and :class:`StepProgram`, the step itself.
:mod:`~neuroadapt.sim.engine.graph`
    The passes on the traced step (decompositions, lifting and folding, constant pools).
:mod:`~neuroadapt.sim.engine.compiled`
    :class:`CompiledChunk` and its package cache.
:mod:`~neuroadapt.sim.engine.blocks`
    Member blocks on CPU (:class:`BlockedChunk`, :func:`plan_blocks`, :func:`compiled_runner`).
:mod:`~neuroadapt.sim.engine.ckernel`
    The traced step written out as C and built by the system compiler in about a second
    (:class:`CKernelChunk`): the engine of single runs and small batches.
"""
from .blocks import (DEFAULT_BLOCK_ELEMENTS, MAX_BLOCK, MIN_BLOCK, BlockCarry, BlockedChunk, block_plan,
                     compiled_runner, default_block_size, plan_blocks)
from .carry import Carry, Packer, PoolCarry, member_dim
from .ckernel import CKernelChunk, UnsupportedOp
from .compiled import (CPU_INDUCTOR_CONFIGS, ENGINE_VERSION, CompiledChunk, cache_dir, compile_available,
                       compile_cache_info)
from .graph import DECOMPOSITIONS, NotBatchGeneric, check_no_member_constants, lift_and_fold, pool_constants
from .program import ACC_NAMES, REASONS, RunPlan, StepProgram, warn_once

__all__ = ["ACC_NAMES", "BlockCarry", "BlockedChunk", "CKernelChunk", "CPU_INDUCTOR_CONFIGS", "Carry", "CompiledChunk",
           "DECOMPOSITIONS", "DEFAULT_BLOCK_ELEMENTS", "ENGINE_VERSION", "MAX_BLOCK", "MIN_BLOCK",
           "NotBatchGeneric", "Packer", "PoolCarry", "REASONS", "RunPlan", "StepProgram", "block_plan",
           "cache_dir", "check_no_member_constants", "compile_available", "compile_cache_info",
           "compiled_runner", "default_block_size", "lift_and_fold", "member_dim", "plan_blocks",
           "pool_constants", "UnsupportedOp", "warn_once"]
