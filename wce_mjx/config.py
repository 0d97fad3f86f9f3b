"""Frozen configuration dataclasses; the defaults are the paper's values (section IV-A).

Every module takes its settings from one of these. The command lines (`wce_mjx.cli`) are
generated from the fields, so a field added here is a flag everywhere it is used.
Units: metres, seconds, radians, unless a field's comment says otherwise.
"""

from __future__ import annotations

import dataclasses
import math


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field."""


def _check(cond: bool, field: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{field}: {msg}")


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The overhead RGB-D camera (a pinhole looking straight down at the table centre)."""

    image_size: int = 128  # pixels, square (paper: 128 x 128)
    height: float = 1.0  # camera height above the table, m
    fovy_deg: float = 40.0  # full vertical (= horizontal) field of view, degrees
    depth_range: float = 0.15  # heights 0 .. depth_range above the table map to depth 0 .. 255

    def validate(self, prefix: str = "camera") -> None:
        _check(self.image_size >= 8, f"{prefix}.image_size", f"must be >= 8, got {self.image_size}")
        _check(self.height > 0.2, f"{prefix}.height", f"must be > 0.2 m, got {self.height}")
        _check(0 < self.fovy_deg < 170, f"{prefix}.fovy_deg", f"must be in (0, 170), got {self.fovy_deg}")
        _check(self.depth_range > 0, f"{prefix}.depth_range", f"must be > 0, got {self.depth_range}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The grasp world: workspace, episode timing and success criterion."""

    workspace_half: float = 0.15  # block COM and grasp x, y lie in [-0.15, 0.15] (30 x 30 cm)
    dt: float = 0.004  # physics time step, s
    t_descend: float = 0.25  # s, gripper moves down from above the tallest block
    t_close: float = 0.25  # s, fingers close on a ramped target
    t_lift: float = 0.3  # s
    t_hold: float = 0.1  # s
    lift_height: float = 0.15  # m the gripper rises during the lift phase
    success_rise: float = 0.075  # m the block's COM must have risen at the end of the hold
    grip_force: float = 15.0  # N, force limit of each finger actuator
    solver_iterations: int = 4  # Newton iterations (2 gave NaNs in the prototype)
    ls_iterations: int = 6
    camera: CameraConfig = CameraConfig()

    def validate(self, prefix: str = "env") -> None:
        _check(0 < self.workspace_half <= 0.3, f"{prefix}.workspace_half",
               f"must be in (0, 0.3] m, got {self.workspace_half}")
        _check(0 < self.dt <= 0.01, f"{prefix}.dt", f"must be in (0, 0.01] s, got {self.dt}")
        for name in ("t_descend", "t_close", "t_lift", "t_hold"):
            v = getattr(self, name)
            _check(v > 0 and v >= self.dt, f"{prefix}.{name}", f"must be >= dt > 0, got {v}")
        _check(self.lift_height > 0, f"{prefix}.lift_height", f"must be > 0, got {self.lift_height}")
        _check(0 < self.success_rise <= self.lift_height, f"{prefix}.success_rise",
               f"must be in (0, lift_height={self.lift_height}], got {self.success_rise}")
        _check(self.grip_force > 0, f"{prefix}.grip_force", f"must be > 0, got {self.grip_force}")
        _check(self.solver_iterations >= 1, f"{prefix}.solver_iterations", "must be >= 1")
        _check(self.ls_iterations >= 1, f"{prefix}.ls_iterations", "must be >= 1")
        self.camera.validate(f"{prefix}.camera")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic: 4 conv layers (32 channels, stride 2, kernels 7, 5, 5, 3), FC 300, 200."""

    channels: tuple[int, ...] = (32, 32, 32, 32)
    kernels: tuple[int, ...] = (7, 5, 5, 3)
    stride: int = 2
    hidden: tuple[int, ...] = (300, 200)
    compute_dtype: str = "float32"  # "float32" or "bfloat16" (params stay float32)

    def validate(self, prefix: str = "net") -> None:
        _check(len(self.channels) == len(self.kernels) and len(self.channels) >= 1,
               f"{prefix}.channels", "channels and kernels must be non-empty and of equal length")
        _check(all(c > 0 for c in self.channels), f"{prefix}.channels", "must be positive")
        _check(all(k > 0 for k in self.kernels), f"{prefix}.kernels", "must be positive")
        _check(self.stride >= 1, f"{prefix}.stride", f"must be >= 1, got {self.stride}")
        _check(all(h > 0 for h in self.hidden), f"{prefix}.hidden", "must be positive")
        _check(self.compute_dtype in ("float32", "bfloat16"), f"{prefix}.compute_dtype",
               f"must be 'float32' or 'bfloat16', got {self.compute_dtype!r}")


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Algorithm 1 (CE / WCE over the critic). Defaults: the paper's DDPG-WCE."""

    iterations: int = 3  # R
    population: int = 64  # N samples per iteration (plus the current mean)
    elites: int = 6  # M
    init_var: float = 0.09  # initial sigma^2 (per action dimension)
    temperature: float = 0.2  # T of w = exp(Q / T)
    actor_init: bool = True  # start from the actor's action (else from 0)
    weighted: bool = True  # weighted elite statistics (else equal weights)
    record_best: bool = True  # return the best action seen (else the last elite mean)
    var_floor: float = 1e-6  # sigma^2 is floored at this after every update

    def validate(self, prefix: str = "search") -> None:
        _check(self.iterations >= 1, f"{prefix}.iterations", f"must be >= 1, got {self.iterations}")
        _check(self.population >= 1, f"{prefix}.population", f"must be >= 1, got {self.population}")
        _check(1 <= self.elites <= self.population + 1, f"{prefix}.elites",
               f"must be in [1, population + 1 = {self.population + 1}], got {self.elites}")
        _check(self.init_var > 0 and math.isfinite(self.init_var), f"{prefix}.init_var",
               f"must be > 0, got {self.init_var}")
        _check(self.temperature > 0, f"{prefix}.temperature",
               f"must be > 0, got {self.temperature}")
        _check(self.var_floor >= 0, f"{prefix}.var_floor", f"must be >= 0, got {self.var_floor}")
