"""The benchmarks' training configs are valid (they are built only on a GPU machine, where a
bad one would cost a GPU run), for the paper scale and --quick."""

import dataclasses

import pytest

from wce_mjx.lab.bench import profile, scaling
from wce_mjx.lab.bench import train as bench_train


@pytest.mark.parametrize("quick", [True, False])
def test_benchmark_training_configs_validate(quick):
    base = bench_train.base_config(quick)
    base.validate()
    for seeds, seed_vmap in ((1, 0), (5, 0), (5, 1)):
        dataclasses.replace(base, seeds=seeds, seed_vmap=seed_vmap).validate()
    for seeds in (1, 2, 4, 8):
        scaling.train_config(seeds, quick).validate()
    if not quick:
        assert base.env.camera.image_size == 128 and base.ddpg.batch_size == 256


@pytest.mark.parametrize("quick", [True, False])
def test_profile_configs_validate(quick):
    for phase, seeds in profile.CASES[quick]:
        cfg = profile.profile_config(quick, phase, seeds)
        cfg.validate()
        assert cfg.chunk == cfg.ddpg.num_envs and cfg.train_sl == (phase == "sl")


def test_profile_summary_counts_stream_kernels_once_and_attributes_scopes():
    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #7"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 9, "args": {"name": "XLA Ops"}}]

    def k(name, ts, dur, tid=7, op=None):
        return {"ph": "X", "pid": 1, "tid": tid, "name": name, "ts": ts, "dur": dur,
                "args": {"hlo_op": op or name}}

    kernels = [k("gemm_a", 0, 10, op="dot.1"), k("fusion.2", 5, 10),  # overlap 5..10
               k("fusion.3", 40, 20), k("fusion.4", 100, 0)]
    dup = [k(e["name"], e["ts"], e["dur"], tid=9) for e in kernels]  # the XLA Ops repeat
    host = [{"ph": "X", "pid": 2, "tid": 1, "name": "launch", "ts": 0, "dur": 500, "args": {}}]
    ops = {"dot.1": "jit(chunk)/while/body/update/dot_general",
           "fusion.2": "jit(chunk)/collect/while/body/mul",
           "fusion.3": "jit(chunk)/collect/update/add"}  # innermost scope counts
    s = profile.summarise_trace(meta + kernels + dup + host, iters=2, ops=ops)
    assert s["device"] == ["/device:GPU:0"] and s["kernel_source"] == "stream threads"
    assert s["kernels_per_iter"] == 2.0
    assert s["busy_ms_per_iter"] == pytest.approx((15 + 20) / 1e3 / 2)
    assert s["busy_share"] == pytest.approx(35 / 100)
    assert s["by_scope"] == pytest.approx({"update": 30 / 2e3, "collect": 10 / 2e3,
                                           "unattributed": 0.0})
    assert [t["name"] for t in s["top"]][:2] == ["fusion.3", "gemm_a"]
    assert {t["name"] for t in s["threads"]} == {"Stream #7", "XLA Ops"}


def test_gpu_kernel_names_and_fusions_without_metadata_find_their_scope():
    """A GPU kernel is named after its instruction with "." written "_" (and its event may
    carry no hlo_op, or a command buffer's); a fusion without metadata takes its fused
    computation's op_name. What stays unattributed is listed with what was looked up."""
    text = """
%fused_computation.2 (param_0.1: f32[4]) -> f32[4] {
  %param_0.1 = f32[4]{0} parameter(0)
  ROOT %reduce.7 = f32[4]{0} add(%param_0.1, %param_0.1), metadata={op_name="jit(g)/solve/add"}
}

ENTRY %main.3 (x.1: f32[4]) -> f32[4] {
  %x.1 = f32[4]{0} parameter(0), metadata={op_name="x"}
  %input_reduce_fusion.2 = f32[4]{0} fusion(%x.1), kind=kInput, calls=%fused_computation.2
  ROOT %loop_add_fusion.1 = f32[4]{0} fusion(%input_reduce_fusion.2), kind=kLoop, calls=%fc.9, \
metadata={op_name="jit(g)/collision/add"}
}
"""
    ops = profile.op_names(text)
    assert ops["input_reduce_fusion.2"] == "jit(g)/solve/add"  # from its fused computation
    assert ops["input_reduce_fusion_2"] == ops["input_reduce_fusion.2"]
    assert ops["loop_add_fusion_1"] == "jit(g)/collision/add"
    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #7"}}]
    ev = [{"ph": "X", "pid": 1, "tid": 7, "name": n, "ts": ts, "dur": 10, "args": a}
          for n, ts, a in (("input_reduce_fusion_2", 0, {}),
                           ("loop_add_fusion_1", 20, {"hlo_op": "loop_add_fusion.1"}),
                           ("memcpy32_post", 40, {}),
                           # inside a command buffer (a CUDA graph), hlo_op names the buffer
                           ("input_reduce_fusion_2", 60, {"hlo_op": "command_buffer_5"}))]
    s = profile.summarise_trace(meta + ev, 1, ops, scopes=("solve", "collision"))
    assert s["by_scope"] == pytest.approx({"solve": 0.02, "collision": 0.01,
                                           "unattributed": 0.01})
    assert s["unattributed_top"] == [{"name": "memcpy32_post", "ms_per_iter": 0.01,
                                      "hlo_op": "", "op_name": ""}]


def test_op_names_read_the_name_stack_of_a_compiled_module():
    import jax
    import jax.numpy as jnp

    def f(x):
        with jax.named_scope("update"):
            x = jnp.tanh(x @ x)
        with jax.named_scope("collect"):
            return jnp.sin(x) * 3.0

    text = jax.jit(f).lower(jnp.ones((4, 4))).compile().as_text()
    scopes = {profile.scope_of(v) for v in profile.op_names(text).values()}
    assert {"update", "collect"} <= scopes
    assert profile.scope_of("jit(f)/while/body/add") == "unattributed"


def test_markdown_tables_show_dicts_inline_and_lists_as_their_own_tables(tmp_path, monkeypatch):
    from wce_mjx.lab.bench import report

    monkeypatch.setattr(report, "ROOT", tmp_path)
    bench = tmp_path / "bench"
    report.record("profile", [{"phase": "ddpg", "seeds": 5, "by_scope": {"update": 1.5},
                               "top": [{"name": "fusion.1", "ms_per_iter": 0.25}]}], bench)
    md = tmp_path / "B.md"
    report.render_markdown(bench, md)
    text = md.read_text()
    assert "| phase | seeds | by_scope |" in text and "| ddpg | 5 | update 1.5 |" in text
    assert "top (phase ddpg, seeds 5):" in text and "| fusion.1 | 0.25 |" in text


def test_step_profile_names_collision_and_make_constraint_and_counts_loops_once():
    import jax
    from mujoco import mjx

    from wce_mjx import env as E
    from wce_mjx.lab.bench import step

    # one mjx.step of the world's model: the stages the tool names are the same functions
    # in every step of the grasp episode it profiles, and one step lowers in a fraction of
    # the episode's time
    mx = E.GraspEnv().physics.mx
    dx = mjx.make_data(mx, impl="jax")

    def text() -> str:
        # a new function each time: jit would reuse the first trace for the same one
        return jax.jit(lambda m, d: mjx.step(m, d)).lower(mx, dx).as_text(debug_info=True)

    plain = text()
    with step.scoped_stages():
        scoped = text()
    assert "/collision/" in scoped and "/make_constraint/" in scoped
    assert "/collision/" not in plain and "/solve/" in plain  # MJX's own scopes stay
    assert "/collision/" not in text()  # restored on exit
    # CPU traces: a while op's event contains its body's; skip_loops counts each op once
    meta = [{"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}}]
    ev = [{"ph": "X", "pid": 2, "tid": 1, "name": n, "ts": ts, "dur": d, "args": {"hlo_op": n}}
          for n, ts, d in (("while.3", 0, 100), ("fusion.1", 10, 60), ("fusion.2", 70, 30))]
    ops = {"while.3": "jit(f)/step/forward/solve/while", "fusion.1": "jit(f)/solve/x",
           "fusion.2": "jit(f)/fwd_position/collision/y"}
    both = profile.summarise_trace(meta + ev, 1, ops, scopes=step.STAGES)
    once = profile.summarise_trace(meta + ev, 1, ops, scopes=step.STAGES, skip_loops=True)
    assert both["by_scope"]["solve"] == pytest.approx(0.16)
    assert once["by_scope"] == pytest.approx({"solve": 0.06, "collision": 0.03})
