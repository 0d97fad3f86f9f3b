"""Checkpoints restore on a machine whose devices differ from the writer's."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WRITE = """
import jax, jax.numpy as jnp
from pathlib import Path
from wce_mjx import checkpoints
dev = jax.devices()[3]  # a device the reader does not have (like a GPU's cuda:0 on a CPU)
tree = {"w": jax.device_put(jnp.arange(6.0).reshape(2, 3), dev),
        "b": jax.device_put(jnp.ones(3, jnp.int32), dev)}
checkpoints.save(Path(r"{d}"), 7, tree)
"""

READ = """
import jax, jax.numpy as jnp, numpy as np
from pathlib import Path
from wce_mjx import checkpoints
abstract = {"w": jax.ShapeDtypeStruct((2, 3), jnp.float32),
            "b": jax.ShapeDtypeStruct((3,), jnp.int32)}
step, tree = checkpoints.restore(Path(r"{d}"), abstract)
assert step == 7, step
np.testing.assert_array_equal(np.asarray(tree["w"]), np.arange(6.0).reshape(2, 3))
np.testing.assert_array_equal(np.asarray(tree["b"]), np.ones(3))
print("restored on", list(tree["w"].devices()))
"""


def _python(code: str, devices: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
           "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300)


def test_restore_on_other_devices_than_the_writer(tmp_path):
    """Written on device 3 of 4 (as an export written on a GPU), read by a 1-device process:
    orbax alone fails with 'topology mismatch'; checkpoints.restore places the leaves here."""
    d = tmp_path / "ck"
    w = _python(WRITE.replace("{d}", str(d)), devices=4)
    assert w.returncode == 0, w.stderr[-2000:]
    r = _python(READ.replace("{d}", str(d)), devices=1)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "restored on [CpuDevice(id=0)]" in r.stdout
