"""MPPIConfig: sampling, horizon and cost weights of the MPPI-CBF controller, declared once.

Its own module so that the cost terms (``control/costs/``) can read their weights from it
without importing the controller that sums them.
"""

from __future__ import annotations

from dataclasses import dataclass

from bt_companion.settings import check_settings, setting


@dataclass(frozen=True)
class MPPIConfig:
    """Sampling, horizon and cost weights; defaults are the paper's where it gives them."""

    samples: int = setting(1000, "MPPI samples K", minimum=2, maximum=65536)
    horizon: int = setting(30, "MPPI horizon T (steps)", minimum=1, maximum=500)
    dt: float = setting(0.1, "MPPI step (s); match the tick period", minimum=0.01)
    temperature: float = setting(5.0, "MPPI temperature lambda", above=0.0)
    noise_sigma: tuple[float, float, float] = setting(
        (1.5, 1.5, 2.0), "std of the sampled accelerations (x, y, yaw)", above=0.0)
    noise_scale_min: float = setting(0.1, "per-sample scale of sigma, log-uniform in [this, 1]",
                                     above=0.0, maximum=1.0)
    w_x: float = setting(50.0, "tracking weight along the goal's x", minimum=0.0)
    w_y: float = setting(10.0, "tracking weight along the goal's y", minimum=0.0)
    w_yaw: float = setting(2.0, "weight for facing the goal's yaw", minimum=0.0)
    w_o: float = setting(10000.0, "obstacle cost where costmap >= tau", minimum=0.0)
    tau: float = setting(50.0, "costmap threshold", minimum=1.0, maximum=100.0)
    w_cbf: float = setting(2000.0, "weight of the CBF violation cost", minimum=0.0)
    cbf_gamma: float = setting(0.2, "CBF decay rate: h(x+) >= (1 - gamma) h(x)", minimum=1e-3, maximum=1.0)
    person_radius: float = setting(1.0, "intimate-zone radius r (m)", minimum=0.01)
    shield: bool = setting(True, "project the first command onto the CBF-safe set (cbf.shield); false sends "
                                 "MPPI's command as it is (the ablation without the CBF)")
    w_acc: tuple[float, float, float] = setting(
        (0.5, 0.5, 0.2), "smoothness weights on the accelerations (x, y, yaw)", minimum=0.0)
    tracking_frame: str = setting("goal", "frame of the w_x/w_y errors: the goal's yaw, or odom",
                                  choices=("goal", "odom"))
    people_range_m: float = setting(8.0, "people farther than this are left out of the CBF (m)", above=0.0)
    noise_pool: int = setting(4, "noise drawn ahead, in batches of K (each call takes a random window)",
                              minimum=1)
    seed: int = setting(0, "noise seed; the same seed gives the same commands")
    device: str = setting("cpu", "torch device: cpu, cuda, cuda:N or auto")
    compile: bool = setting(False, "torch.compile the batch (fused.py): faster calls, tens of seconds to start")
    threads: int | None = setting(None, "torch intra-op threads during command(); None: leave torch's setting",
                                  minimum=1)

    def __post_init__(self) -> None:
        check_settings(self)
        if len(self.noise_sigma) != 3:
            raise ValueError(f"MPPIConfig.noise_sigma must be three positive numbers, got {self.noise_sigma}")
        if len(self.w_acc) != 3:
            raise ValueError(f"MPPIConfig.w_acc must be three non-negative numbers, got {self.w_acc}")
