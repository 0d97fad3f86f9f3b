"""Checkpoints of whole training states (Orbax), written atomically.

Orbax writes each step into a temporary folder and renames it when complete, so a run killed
at any moment (even `kill -9`) leaves either the previous checkpoint or the new one, never a
half-written one. `restore` checks the tree against the expected structure and raises
`CheckpointError` with the folder's name when a checkpoint is missing or unreadable.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from wce_mjx import sharding


class CheckpointError(RuntimeError):
    """A checkpoint folder is missing, empty or corrupt."""


def _manager(directory: Path, keep: int = 2) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False,
                                           create=True)
    return ocp.CheckpointManager(directory.resolve(), options=options)


def save(directory: Path, step: int, state: Any, keep: int = 2) -> None:
    """Save `state` (any pytree of arrays) as `step`; keeps the newest `keep` steps."""
    with _manager(directory, keep) as mngr:
        mngr.save(step, args=ocp.args.StandardSave(state), force=True)
        mngr.wait_until_finished()


def latest_step(directory: Path) -> int | None:
    if not directory.exists():
        return None
    with _manager(directory) as mngr:
        return mngr.latest_step()


def _placed(abstract_state: Any) -> Any:
    """Leaves without a sharding get one on this process's first device, so that a checkpoint
    written on another machine (e.g. a GPU's `cuda:0`) restores here instead of failing with
    orbax's topology mismatch."""
    here = sharding.local_sharding()

    def place(x: Any) -> Any:
        if isinstance(x, jax.ShapeDtypeStruct) and getattr(x, "sharding", None) is None:
            return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=here)
        return x

    return jax.tree_util.tree_map(place, abstract_state)


def _restore_args(abstract_state: Any, partial: bool) -> Any:
    if not partial:
        return ocp.args.StandardRestore(abstract_state)
    return ocp.args.PyTreeRestore(
        item=abstract_state, partial_restore=True,
        restore_args=ocp.checkpoint_utils.construct_restore_args(abstract_state))


def restore(directory: Path, abstract_state: Any, step: int | None = None,
            partial: bool = False) -> tuple[int, Any]:
    """Restore the newest (or given) step into the structure of `abstract_state`.

    abstract_state: a pytree of jax.ShapeDtypeStruct (e.g. from jax.eval_shape); leaves with
    a sharding are restored with it, the others onto this process's first device.
    partial: `abstract_state` is a subtree of what was saved (nested dicts keyed by the saved
    names, e.g. {"agent": {"actor": ...}} of a training state); only its arrays are read.
    """
    abstract_state = _placed(abstract_state)
    if not directory.exists():
        raise CheckpointError(f"no checkpoint folder at {directory}")
    with _manager(directory) as mngr:
        step = mngr.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no complete checkpoint in {directory}")
        try:
            state = mngr.restore(step, args=_restore_args(abstract_state, partial))
        except Exception as e:  # orbax raises many types for unreadable data
            first = (str(e).strip().splitlines() or [""])[0][:200]
            older = [s for s in sorted(mngr.all_steps(), reverse=True) if s < step]
            intact = next((s for s in older if _readable(mngr, s, abstract_state, partial)),
                          None)
            hint = (f"; the newest intact one is step {intact}: move {directory / str(step)} "
                    f"away to resume from it" if intact is not None else
                    "; no older intact checkpoint")
            raise CheckpointError(
                f"checkpoint {directory / str(step)} is corrupt or does not match this "
                f"run's configuration ({type(e).__name__}: {first}){hint}") from None
    leaves_ok = jax.tree_util.tree_structure(state) == jax.tree_util.tree_structure(abstract_state)
    if not leaves_ok:
        raise CheckpointError(f"checkpoint {directory / str(step)} has an unexpected structure")
    return step, state


def _readable(mngr: ocp.CheckpointManager, step: int, abstract_state: Any,
              partial: bool = False) -> bool:
    try:
        mngr.restore(step, args=_restore_args(abstract_state, partial))
        return True
    except Exception:  # noqa: BLE001 - any failure means "not intact"
        return False
