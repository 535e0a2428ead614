"""aifpaper: the executable companion of 'Goal-directed visual attention using a deep active inference model'.

import aifpaper as ap
worlds = ap.Worlds([ap.SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1))])  # a batch of one world
image, proprioception = worlds.sense()
logs = ap.run_trials([ap.presets["focus_static_invisible_red"]], vae=ap.load_vae())
"""

__version__ = "0.1.0"

from . import numerics  # first: it pins the arithmetic before numpy and torch load  # noqa: I001
from . import calibration, camera, intentions, metrics, needs, reference, stability  # noqa: E402
from .agent import Agent, AgentParams, Attention, DivergenceError, ModeSchedule  # noqa: E402
from .camera import CameraConfig  # noqa: E402
from .condition import conditions  # noqa: E402
from .dataset import DatasetConfig, collect  # noqa: E402
from .env import AIFPolicy  # noqa: E402
from .plumbing import paths, profiles  # noqa: E402
from .sweep import run_sweep  # noqa: E402
from .trial import TrialSpec, presets, run_trials, with_seeds  # noqa: E402
from .vae import VAE, VAEConfig, load_focus, load_vae  # noqa: E402
from .world import Ball, SceneConfig, Timing  # noqa: E402
from .worlds import Worlds  # noqa: E402

numerics.check()

__all__ = [
    "AIFPolicy", "Agent", "AgentParams", "Attention", "Ball", "CameraConfig", "DatasetConfig", "DivergenceError",
    "ModeSchedule", "SceneConfig", "Timing", "TrialSpec", "VAE", "VAEConfig", "Worlds", "calibration", "camera",
    "collect", "conditions", "intentions", "load_focus", "load_vae", "metrics", "needs", "paths", "presets", "profiles",
    "reference", "run_sweep", "run_trials", "stability", "with_seeds",
]  # fmt: skip
