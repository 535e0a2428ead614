"""Named VAE recipes: the complete config (networks and training) of each model this project trains.

Every value is spelled out, so a recipe does not change when a VAEConfig default does.
"""

from __future__ import annotations

from .config import VAEConfig


def ideal() -> VAEConfig:
    """The shipped compact model, the bundle data/ideal/ (its card's "config"): gated keypoint encoder, heatmap
    decoder, a small coordinate prior variance and a short cosine-decayed run (6 epochs of 42,300 frames,
    about 14 minutes on one CPU thread)."""
    return VAEConfig(
        encoder="gated_keypoint",
        decoder="heatmap",
        n_objects=2,
        n_free=2,
        image_size=32,
        width=32,
        dec_width=32,
        enc_hidden=256,
        prior_var_coord=0.001,
        prior_var_free=1.0,
        kl_weight=2.0,
        lr=0.002,
        lr_min=1e-5,
        lr_schedule="cosine",
        weight_decay=1e-4,
        warmup_steps=500,
        batch_size=128,
        epochs=6,
        val_fraction=0.1,
        seed=0,
    )


def thesis_network() -> VAEConfig:
    """The thesis network and training (docs/model.md, The VAE): the ResNet encoder and decoder, prior variance 1, AdamW
    lr 1e-3 constant after 1000 warm-up steps, weight decay 1e-4, batch 1024, 250 epochs, a 90/10 split
    (`aifpaper train --thesis`; about a day on this CPU)."""
    return VAEConfig(
        encoder="resnet",
        decoder="resnet",
        n_objects=2,
        n_free=2,
        image_size=32,
        prior_var_coord=1.0,
        prior_var_free=1.0,
        kl_weight=2.0,
        lr=1e-3,
        lr_min=1e-5,
        lr_schedule="constant",
        weight_decay=1e-4,
        warmup_steps=1000,
        batch_size=1024,
        epochs=250,
        val_fraction=0.1,
        seed=0,
    )


# Further recipes (one function each, returning a VAEConfig) go below.
