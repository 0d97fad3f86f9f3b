"""Where a training chunk's device time goes: a `jax.profiler` trace of one steady chunk,
summarised on the machine that ran it (the raw trace of one DDPG round holds ~10^5 kernel
events; it is not brought back).

For the DDPG phase with 1 and 5 seeds (--quick: 1 and 2) and the SL phase with 1 seed, each at
chunk = one round (num_envs iterations): build, init, compile, two warm-up chunks, the median
of three timed chunks, then one traced chunk, all calls of one compiled executable. Rows (one
per phase and seed count):
- wall_ms_per_iter: the untraced median chunk over its iterations;
- busy_ms_per_iter: device time covered by at least one kernel (the union of the kernels'
  intervals), and busy_share = busy / the kernels' span (first start to last end). A low
  share means the device waits on kernel launches, host round trips (e.g. a while loop's
  condition) or the host;
- kernels_per_iter: kernel launches per iteration;
- by_scope: kernel time per iteration under each `jax.named_scope` the trainers set
  (collect, update, sl_batch, sl_update), found through the compiled module's op_name
  metadata of the kernel's HLO instruction, else under "unattributed";
- top: the 25 kernels (or CPU ops) with the most time, ms per iteration and count;
- unattributed_top: the 10 unattributed kernels with the most time, each with the HLO op
  its event names (args "hlo_op", else "") and the op_name found for it ("" = none), so a
  trace whose kernels miss their scope says why;
- threads: every traced thread of the device process, with event count and total ms, so that
  a trace whose layout differs from the one assumed here can still be read.
`python -m wce_mjx.lab.bench profile [--quick]` -> profile.json.
"""

from __future__ import annotations

import collections
import dataclasses
import gzip
import json
import re
import tempfile
from pathlib import Path
from typing import Any

import jax

from wce_mjx.lab.bench.report import DEFAULT_OUT, record
from wce_mjx.lab.bench.train import base_config, time_chunks

SCOPES = ("collect", "update", "sl_batch", "sl_update")


def union_us(intervals: list[tuple[float, float]]) -> float:
    """Total length of the union of [start, end) intervals (microseconds)."""
    total, end = 0.0, float("-inf")
    for s, e in sorted(intervals):
        if e <= end:
            continue
        total += e - max(s, end)
        end = e
    return total


_LOOP = re.compile(r"(while|conditional)(\.\d+)?$")
_HLO_LINE = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+) = .*?op_name="([^"]+)"', re.M)


_FUSION_LINE = re.compile(
    r'^\s*(?:ROOT\s+)?%?([\w.\-]+) = [^\n]*?\bfusion\([^\n]*?calls=%?([\w.\-]+)', re.M)
_COMPUTATION = re.compile(r'^(?:ENTRY\s+)?%?([\w.\-]+)\s*[(].*?\{\s*$', re.M)


def kernel_key(name: str) -> str:
    """An HLO instruction name as a GPU kernel is named after it: XLA's kernel names write its
    "." and "-" as "_" (instruction input_reduce_fusion.2 runs as kernel
    input_reduce_fusion_2)."""
    return name.replace(".", "_").replace("-", "_")


def op_names(hlo_text: str) -> dict[str, str]:
    """Instruction name -> its op_name metadata (the JAX name stack, e.g.
    "jit(chunk)/while/body/update/..."), from a compiled module's text. Each name is also
    keyed as its kernel is named (`kernel_key`), and a fusion without metadata of its own
    takes the op_name of the first instruction of its fused computation that has one."""
    ops = {m.group(1): m.group(2) for m in _HLO_LINE.finditer(hlo_text)}
    starts = [(m.start(), m.group(1)) for m in _COMPUTATION.finditer(hlo_text)]
    first: dict[str, str] = {}  # computation -> the first op_name inside it
    for i, (pos, comp) in enumerate(starts):
        end = starts[i + 1][0] if i + 1 < len(starts) else len(hlo_text)
        m = re.search(r'op_name="([^"]+)"', hlo_text[pos:end])
        if m:
            first[comp] = m.group(1)
    for m in _FUSION_LINE.finditer(hlo_text):
        if m.group(1) not in ops and m.group(2) in first:
            ops[m.group(1)] = first[m.group(2)]
    ops.update({kernel_key(k): v for k, v in list(ops.items()) if kernel_key(k) not in ops})
    return ops


def scope_of(op_name: str, scopes: tuple[str, ...] = SCOPES) -> str:
    """The innermost scope of `scopes` (default the trainers', SCOPES) among the name stack's
    components."""
    parts = op_name.split("/")
    found = [(i, p) for i, p in enumerate(parts) if p in scopes]
    return max(found)[1] if found else "unattributed"


def summarise_trace(events: list[dict[str, Any]], iters: int, ops: dict[str, str] | None = None,
                    top: int = 25, scopes: tuple[str, ...] = SCOPES,
                    skip_loops: bool = False) -> dict[str, Any]:
    """Kernel statistics per iteration from Trace Event Format events (perfetto JSON).

    The device is the process named "/device:..." (a GPU), or "/host:CPU" without one. On a
    GPU the kernels are the events of its "Stream" threads (the other threads repeat them as
    XLA ops and modules); on the CPU, the events that name an HLO op (args "hlo_op"; a while
    loop's op then contains its body's, so CPU scope totals count nested ops twice). ops:
    instruction name -> op_name (`op_names`), to attribute each kernel, by its name or else its
    "hlo_op" argument, to a scope of `scopes`. skip_loops: leave out the CPU events of
    while / conditional ops (they contain their bodies' events: counted once, not twice)."""
    names: dict[tuple[Any, Any], str] = {}
    procs: dict[Any, str] = {}
    for e in events:
        if e.get("ph") == "M" and e.get("name") == "process_name":
            procs[e.get("pid")] = e.get("args", {}).get("name", "")
        elif e.get("ph") == "M" and e.get("name") == "thread_name":
            names[(e.get("pid"), e.get("tid"))] = e.get("args", {}).get("name", "")
    dev = [p for p, n in procs.items() if n.startswith("/device:")]
    dev = dev or [p for p, n in procs.items() if n.startswith("/host:CPU")]
    complete = [e for e in events if e.get("ph") == "X" and e.get("pid") in dev]
    threads: dict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0])
    for e in complete:
        t = threads[names.get((e["pid"], e.get("tid")), str(e.get("tid")))]
        t[0] += 1
        t[1] += e.get("dur", 0.0)
    streams = [e for e in complete
               if names.get((e["pid"], e.get("tid")), "").lower().startswith("stream")]
    kernels = streams or [e for e in complete if "hlo_op" in e.get("args", {})
                          and not (skip_loops and _LOOP.match(e.get("name", "")))]
    ops = ops or {}
    per_name: dict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0])
    per_scope: dict[str, float] = collections.defaultdict(float)
    missed: dict[str, list[Any]] = {}  # kernel name -> [ms, hlo_op, op_name found]
    for e in kernels:
        n = per_name[e.get("name", "?")]
        n[0] += 1
        n[1] += e.get("dur", 0.0)
        hlo_op = e.get("args", {}).get("hlo_op", "")
        # the kernel's own name first (op_names keys each instruction as its kernel is named
        # too): inside an XLA command buffer (a CUDA graph) hlo_op names the buffer instead
        op_name = ops.get(e.get("name", ""), "") or ops.get(hlo_op, "")
        scope = scope_of(op_name, scopes)
        per_scope[scope] += e.get("dur", 0.0)
        if scope == "unattributed":
            missed.setdefault(e.get("name", "?"), [0.0, hlo_op, op_name])[0] += e.get("dur", 0.0)
    busy = union_us([(e["ts"], e["ts"] + e.get("dur", 0.0)) for e in kernels])
    span = (max(e["ts"] + e.get("dur", 0.0) for e in kernels)
            - min(e["ts"] for e in kernels)) if kernels else 0.0
    ranked = sorted(per_name.items(), key=lambda kv: -kv[1][1])[:top]
    return {
        "device": [procs[p] for p in dev],
        "kernel_source": "stream threads" if streams else "device process events",
        "kernels_per_iter": len(kernels) / iters,
        "busy_ms_per_iter": busy / 1e3 / iters,
        "span_ms_per_iter": span / 1e3 / iters,
        "busy_share": busy / span if span else 0.0,
        "by_scope": {k: v / 1e3 / iters for k, v in sorted(per_scope.items())},
        "top": [{"name": k[:160], "ms_per_iter": v[1] / 1e3 / iters, "count_per_iter": v[0] / iters}
                for k, v in ranked],
        "unattributed_top": [{"name": k[:160], "ms_per_iter": v[0] / 1e3 / iters,
                              "hlo_op": v[1][:160], "op_name": v[2][:240]}
                             for k, v in sorted(missed.items(), key=lambda kv: -kv[1][0])[:10]],
        "threads": [{"name": k, "events": int(v[0]), "ms": v[1] / 1e3}
                    for k, v in sorted(threads.items(), key=lambda kv: -kv[1][1])],
    }


def load_trace(directory: Path) -> list[dict[str, Any]]:
    """The events of the newest perfetto (or else TensorBoard-format) JSON trace under
    `directory`."""
    paths = (sorted(directory.rglob("*perfetto_trace.json.gz"), key=lambda p: p.stat().st_mtime)
             or sorted(directory.rglob("*.trace.json.gz"), key=lambda p: p.stat().st_mtime))
    if not paths:
        found = sorted(str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file())
        raise FileNotFoundError(f"no perfetto_trace.json.gz or *.trace.json.gz under "
                                f"{directory}; it holds {found}")
    data = json.loads(gzip.open(paths[-1]).read())
    return data["traceEvents"] if isinstance(data, dict) else data


def profile_phase(phase: Any, keys: jax.Array, iters: int) -> dict[str, Any]:
    """Compile (once: the compiled module gives the op names and runs every call), warm up,
    time and trace one phase's chunk (of `iters` iterations)."""
    state = jax.block_until_ready(phase.init(keys))
    chunk = phase.chunk.lower(state).compile()
    ops = op_names(chunk.as_text())
    state, _ = time_chunks(chunk, state, 2)  # warm-up
    state, median = time_chunks(chunk, state, 3)
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            state, traced = time_chunks(chunk, state, 1)
        summary = summarise_trace(load_trace(Path(tmp)), iters, ops)
    return {"wall_ms_per_iter": 1e3 * median / iters,
            "traced_wall_ms_per_iter": 1e3 * traced / iters, **summary}


CASES = {False: (("ddpg", 1), ("ddpg", 5), ("sl", 1)), True: (("ddpg", 1), ("ddpg", 2), ("sl", 1))}


def profile_config(quick: bool, phase: str, seeds: int) -> Any:
    """The benchmark's training config (bench train's) at chunk = one round of num_envs
    iterations, which keeps the trace small; SL only for the SL case."""
    base = base_config(quick)
    rounds = base.ddpg.num_envs
    return dataclasses.replace(base, chunk=rounds, checkpoint_every=rounds, seeds=seeds,
                               train_sl=phase == "sl",
                               sl=dataclasses.replace(base.sl, iterations=rounds))


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    from wce_mjx import train

    rows: list[dict[str, Any]] = []
    for phase_name, seeds in CASES[quick]:
        cfg = profile_config(quick, phase_name, seeds)
        phase = next(p for p in train.build(cfg)[2] if p.name == phase_name)
        row = {"phase": phase_name, "seeds": seeds, "chunk": cfg.chunk,
               "image": cfg.env.camera.image_size,
               **profile_phase(phase, train.seed_keys(cfg, phase_name), cfg.chunk)}
        rows.append(row)
        print({k: v for k, v in row.items() if k not in ("top", "threads")}, flush=True)
        record("profile", rows, out)
    return rows
