"""VAEConfig and the registry of named encoder and decoder networks.

A VAE is an encoder and a decoder picked by name from ENCODERS and DECODERS. Each registered network says
which architecture options (OPTIONS) it reads; a config that sets an option neither of its networks reads is
rejected, so no setting is silently ignored. Adding a network is one decorated builder:

    @register_decoder("mine", options=("dec_width",))
    def my_decoder(cfg: VAEConfig) -> nn.Module: ...
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields

import torch
from torch import nn

from ..plumbing.checks import integer, number

SCHEDULES = ("constant", "cosine")
OPTIONS = ("width", "dec_width", "enc_hidden", "coord_channels")
"""The architecture options: VAEConfig fields that only some networks read."""


# --------------------------------------------------------------------------------------------------------
# The registry


@dataclass(frozen=True)
class Network:
    """One registered encoder or decoder."""

    build: Callable[[VAEConfig], nn.Module]
    """(cfg) -> the module. An encoder maps images (B, 3, H, W) in [0, 1] to (B, 2L) = [mu | logvar] (latent
    units, log-variance); a decoder maps latents (B, L) to the raw Gaussian mean image (B, 3, H, W)."""
    options: frozenset[str] = frozenset()
    """The architecture options (names in OPTIONS) the network reads; the others must keep their defaults."""

    def __call__(self, cfg: VAEConfig) -> nn.Module:
        return self.build(cfg)


ENCODERS: dict[str, Network] = {}
"""Encoder name -> Network. Filled by register_encoder (the thesis and compact modules)."""
DECODERS: dict[str, Network] = {}
"""Decoder name -> Network. Filled by register_decoder (the thesis and compact modules)."""


def _register(table: dict[str, Network], kind: str, name: str, options: Iterable[str]):
    options = frozenset(options)
    if name in table:
        raise ValueError(f"a {kind} named {name!r} is already registered")
    if not options <= set(OPTIONS):
        raise ValueError(f"{kind} {name!r}: options {sorted(options - set(OPTIONS))} are not in {OPTIONS}")

    def add(build: Callable[[VAEConfig], nn.Module]):
        table[name] = Network(build, options)
        return build

    return add


def register_encoder(name: str, options: Iterable[str] = ()) -> Callable:
    """Decorator: register `build(cfg) -> nn.Module` as encoder `name`, reading the given OPTIONS."""
    return _register(ENCODERS, "encoder", name, options)


def register_decoder(name: str, options: Iterable[str] = ()) -> Callable:
    """Decorator: register `build(cfg) -> nn.Module` as decoder `name`, reading the given OPTIONS."""
    return _register(DECODERS, "decoder", name, options)


ARCHS = {
    "compact": {"encoder": "gated_keypoint", "decoder": "heatmap"},
    "resnet": {"encoder": "resnet", "decoder": "resnet"},
}
"""The two architecture families by their short names: VAEConfig(**ARCHS["resnet"]) is the thesis network."""


# --------------------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class VAEConfig:
    """Architecture, loss and training settings. Training defaults follow the thesis; the default networks
    are the compact ones of the shipped model (recipes.py names the complete recipes)."""

    encoder: str = "gated_keypoint"
    """Encoder network, a name in ENCODERS: "resnet" (the thesis; docs/model.md, The VAE), "conv" (three strided convs),
    "keypoint" (conv + 16x16 soft-argmax keypoints) or "gated_keypoint" (full-resolution soft-argmax
    keypoints with a visibility gate, the shipped model's)."""
    decoder: str = "heatmap"
    """Decoder network, a name in DECODERS: "resnet" (the thesis), "upsample" (fully connected + nearest
    upsampling convs) or "heatmap" (Gaussian heatmaps of the coordinates + a per-pixel MLP, the shipped one)."""
    n_objects: int = 2
    """K, the number of objects with coordinate latents (2 per object). Valid: integer >= 1."""
    n_free: int = 2
    """Free (unsupervised) latents after the 2K coordinates. Valid: integer >= 0."""
    image_size: int = 32
    """Square input/output image side, pixels. Valid: 32 (the networks downsample 32 -> 2 or 4)."""
    width: int = 32
    """Encoder base channels c (conv, keypoint, gated_keypoint encoders). Valid: integer >= 4."""
    dec_width: int = 32
    """Decoder channels d (upsample, heatmap decoders): the heatmap decoder's per-pixel MLP width; for the
    upsampling decoder, convs 2d, d, 3 after a 4d x 4 x 4 map. Valid: integer >= 2."""
    enc_hidden: int = 256
    """Hidden units of the encoder's fully connected head (conv, keypoint, gated_keypoint). Valid: >= 8."""
    coord_channels: bool = False
    """Append the x/y coordinate maps (CoordConv, values in [-1, 1]) to the input of the conv or keypoint
    encoder. The gated_keypoint encoder always appends them."""
    prior_var_coord: float = 1.0
    """Prior variance of the 2K coordinate latents, latent units^2 (thesis 1.0; 1 latent unit = 16 px).
    Valid (0, inf)."""
    prior_var_free: float = 1.0
    """Prior variance of the free latents, latent units^2 (thesis 1.0). Valid (0, inf)."""
    kl_weight: float = 2.0
    """beta_vae, the weight of the KL term (thesis 2). Valid [0, inf)."""
    lr: float = 1e-3
    """AdamW peak learning rate (thesis 1e-3). Valid (0, 1]."""
    lr_min: float = 1e-5
    """Final learning rate of the cosine schedule. Valid [0, lr]."""
    lr_schedule: str = "constant"
    """After warm-up: "constant" (thesis) or "cosine" (decay to lr_min at the last planned step)."""
    weight_decay: float = 1e-4
    """AdamW weight decay (thesis `--reg` 1e-4). Valid [0, inf)."""
    warmup_steps: int = 1000
    """Optimizer steps of linear warm-up from 0.01 lr to lr (thesis 1000). Valid: integer >= 0."""
    batch_size: int = 1024
    """Training batch size, images (thesis 1024). Valid: integer >= 1."""
    epochs: int = 250
    """Training epochs (thesis 250). Valid: integer >= 1."""
    val_fraction: float = 0.1
    """Fraction held out for validation when train() gets no validation frames (thesis 0.1). Valid [0, 1)."""
    seed: int = 0
    """Seed of the initialisation, the split, the shuffling and the sampling noise."""

    def __post_init__(self):
        def bad(name: str, valid: str):
            raise ValueError(f"VAEConfig.{name} = {getattr(self, name)!r} is outside the valid range: {valid}")

        for name, table in (("encoder", ENCODERS), ("decoder", DECODERS)):
            if not isinstance(getattr(self, name), str) or getattr(self, name) not in table:
                bad(name, f"one of the registered {name}s {tuple(sorted(table))}")
        if self.lr_schedule not in SCHEDULES:
            bad("lr_schedule", f"one of {SCHEDULES}")
        for name, lo in (
            ("n_objects", 1),
            ("n_free", 0),
            ("width", 4),
            ("dec_width", 2),
            ("enc_hidden", 8),
            ("warmup_steps", 0),
            ("batch_size", 1),
            ("epochs", 1),
        ):
            integer("VAEConfig", name, getattr(self, name), lo)
        integer("VAEConfig", "seed", self.seed)
        if self.image_size != 32:
            bad("image_size", "32 pixels")
        if not isinstance(self.coord_channels, bool):
            bad("coord_channels", "True or False")
        for name in ("prior_var_coord", "prior_var_free"):
            number("VAEConfig", name, getattr(self, name), 0.0, lo_open=True, unit=" latent units^2")
        for name in ("kl_weight", "weight_decay"):
            number("VAEConfig", name, getattr(self, name), 0.0)
        number("VAEConfig", "lr", self.lr, 0.0, 1.0, lo_open=True)
        if not (isinstance(self.lr_min, int | float) and 0 <= self.lr_min <= self.lr):
            bad("lr_min", f"[0, lr = {self.lr}]")
        if not (isinstance(self.val_fraction, int | float) and 0 <= self.val_fraction < 1):
            bad("val_fraction", "[0, 1)")
        self._check_options()

    def _check_options(self):
        """Every architecture option that neither network reads must keep its default."""
        used = ENCODERS[self.encoder].options | DECODERS[self.decoder].options
        defaults = {f.name: f.default for f in fields(self)}
        for name in OPTIONS:
            value = getattr(self, name)
            if name not in used and value != defaults[name]:
                readers = [f"{kind} {n!r}" for kind, t in (("encoder", ENCODERS), ("decoder", DECODERS))
                           for n, net in t.items() if name in net.options]  # fmt: skip
                raise ValueError(
                    f"VAEConfig.{name} = {value!r} does not apply to encoder {self.encoder!r} with decoder "
                    f"{self.decoder!r} (it is read by {', '.join(readers) or 'no registered network'}); "
                    f"leave it at its default {defaults[name]!r}"
                )

    @property
    def arch(self) -> str:
        """ "resnet" when both networks are the thesis's, else "compact" (the family name on model cards)."""
        return "resnet" if self.encoder == self.decoder == "resnet" else "compact"

    @property
    def latent_dim(self) -> int:
        """L = 2 * n_objects + n_free."""
        return 2 * self.n_objects + self.n_free

    @property
    def n_coord(self) -> int:
        """Number of coordinate latents, 2 * n_objects."""
        return 2 * self.n_objects

    def prior_var(self) -> torch.Tensor:
        """Prior variances per latent (L,) float64: prior_var_coord for the 2K coordinates, then prior_var_free."""
        pv = [self.prior_var_coord] * self.n_coord + [self.prior_var_free] * self.n_free
        return torch.tensor(pv, dtype=torch.float64)


# --------------------------------------------------------------------------------------------------------
# Configs written before the registry

OLD_FLAGS = {"coord_channels": True, "keypoint_head": False, "heatmap_decoder": True, "gated_keypoints": True}
"""The boolean network switches of the earlier config layout, with their defaults there."""


def upgrade_config(config: dict) -> dict:
    """A config dict (a checkpoint's or a model card's "config") in the current fields.

    The earlier layout picked the networks with `arch` ("compact" or "resnet") and the OLD_FLAGS booleans:
    resnet -> encoder and decoder "resnet" (its width, dec_width, enc_hidden and flags did nothing and are
    dropped); compact -> encoder "gated_keypoint" if gated_keypoints, else "keypoint" if keypoint_head, else
    "conv"; decoder "heatmap" if heatmap_decoder else "upsample"; coord_channels is kept for the conv and
    keypoint encoders only (the gated one always has them). A dict in the current layout comes back as is.
    """
    old = dict(config)
    if "arch" not in old and not any(k in old for k in OLD_FLAGS if k != "coord_channels"):
        return old
    if "encoder" in old or "decoder" in old:
        raise ValueError(f"VAE config {config} mixes the earlier layout (arch, flags) with encoder/decoder")
    arch = old.pop("arch", "compact")
    flags = {k: old.pop(k, default) for k, default in OLD_FLAGS.items()}
    if arch == "resnet":
        for name in OPTIONS:
            old.pop(name, None)
        return {**ARCHS["resnet"], **old}
    if arch != "compact":
        raise ValueError(f"VAE config {config}: arch = {arch!r} is not one of ('compact', 'resnet')")
    encoder = "gated_keypoint" if flags["gated_keypoints"] else "keypoint" if flags["keypoint_head"] else "conv"
    new = {"encoder": encoder, "decoder": "heatmap" if flags["heatmap_decoder"] else "upsample", **old}
    if encoder != "gated_keypoint":
        new["coord_channels"] = flags["coord_channels"]
    return new
