"""VAE bundles on disk: one folder per model, written and trusted as a unit.

A bundle is a folder (the shipped ones: data/ideal/ and data/calibrated/) holding

    model.pt        {"config", "state_dict"}, loadable with torch.load(weights_only=True)
    card.json       the model card: how the model was made, and the SHA-256 of every other member
    history.json    the training history (optional)
    recon.npz       reconstructions of fixed validation frames per epoch (optional)
    focus_<k>.csv   the focus sets, header-less N_k x L floats, one per object (optional)
    manifest.json   the SHA-256 of every member, card.json included, and the manifest's format (MANIFEST_FORMAT)

save_vae writes every member into a temporary folder beside the bundle, then the card, then the manifest,
and only then renames it onto the bundle's name, so an interrupted write leaves the previous bundle as it was
and a training run never writes into another model's folder. Everything that reads a bundle (read_card,
verify, load_vae, load_focus, read_history, read_recon) first checks every member named by the manifest
against its hash and refuses a bundle with a missing manifest or a missing or changed member, with a
one-line error naming the file; then the card's own list of hashes must agree with the manifest's.
Configs written in the earlier layout (arch + booleans) are read through config.upgrade_config.

The hashes protect against accidental damage (a flipped byte, a truncated copy, a hand edit of one file,
card.json included) and against stale or mixed files (a member or a card from another training run). They
do not protect against a deliberate forger with write access to the folder: whoever can edit card.json can
rewrite manifest.json to match (write_manifest does exactly that for a bundle whose card checks out).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from .. import camera as C
from .. import numerics
from ..plumbing import atomic, paths
from ..plumbing.cache import jsonable
from .config import VAEConfig, upgrade_config
from .model import VAE, encode_means

DATA = paths.data()
"""The shipped data folder (paths.data)."""
MODEL, CARD, HISTORY, RECON = "model.pt", "card.json", "history.json", "recon.npz"
MANIFEST = "manifest.json"
"""The member written last: the SHA-256 of every other member, card.json included."""
MANIFEST_FORMAT = 1
"""The format of manifest.json that this version writes and reads."""
DEFAULT_BUNDLE = DATA / "ideal"
"""The shipped ideal model's bundle (the `ideal` condition)."""
DEFAULT_PATH = DEFAULT_BUNDLE / MODEL
"""Its weights."""
REGENERATE = (
    "regenerate it with `aifpaper train --out FOLDER` (or the full profile of notebook 02), which writes the "
    "whole bundle at once; a shipped bundle comes back with `git checkout data/`"
)
FOCUS_SELECTION = (
    "encoder means of the training frames whose object k's true projection is within radius_px of the image "
    "centre (16, 16)"
)


def bundle(path: str | Path | None = None) -> Path:
    """The bundle folder of `path` (default: the shipped ideal model): a folder is itself, `.../model.pt`
    is its folder, and any other `<stem>.pt` names the folder `<stem>/` beside it (so `--out build/exp.pt`
    is the bundle build/exp/)."""
    path = Path(path or DEFAULT_BUNDLE)
    if path.name == MODEL:
        return path.parent
    return path.with_suffix("") if path.suffix == ".pt" else path


def paths(path: str | Path | None = None) -> dict[str, Path]:
    """The member files of a bundle (default: the shipped one): "dir", "pt", "card", "history", "recon"."""
    d = bundle(path)
    return {"dir": d, "pt": d / MODEL, "card": d / CARD, "history": d / HISTORY, "recon": d / RECON}


def focus_paths(path: str | Path | None, K: int) -> list[Path]:
    """The focus-set files of a bundle with K objects: focus_0.csv ... focus_<K-1>.csv."""
    return [bundle(path) / f"focus_{k}.csv" for k in range(K)]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path: Path, obj):
    def w(tmp: str):
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1)
            f.write("\n")

    atomic.write(path, w)


def _manifest_digest(manifest: Mapping) -> str:
    """SHA-256 of a manifest's fields but its own "sha256", as sorted-key JSON."""
    blob = json.dumps({k: v for k, v in manifest.items() if k != "sha256"}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _write_manifest(folder: Path, members: Mapping[str, str]) -> dict:
    """Write folder/manifest.json atomically: {"format": MANIFEST_FORMAT, "members": file name -> SHA-256 (hex)
    of every member, card.json among them, sorted by name; "sha256": SHA-256 of the format and the members as
    sorted-key JSON}. Returns it."""
    manifest = {"format": MANIFEST_FORMAT, "members": dict(sorted(members.items()))}
    manifest["sha256"] = _manifest_digest(manifest)
    _write_json(folder / MANIFEST, manifest)
    return manifest


def save_checkpoint(vae: VAE, path: str | Path) -> None:
    """Write one .pt alone, atomically: {"config": the config as a dict, "state_dict": the weights}
    (train's per-epoch checkpoint; a bundle's model.pt has the same format)."""
    blob = {
        "config": asdict(vae.config),
        "state_dict": {k: v.detach().clone() for k, v in vae.state_dict().items()},
    }
    atomic.write(path, lambda tmp: torch.save(blob, tmp))


# --------------------------------------------------------------------------------------------------------
# Writing a bundle as a unit


def check_target(path: str | Path) -> None:
    """Where a bundle may be written: a new folder or an existing bundle (replaced as a unit), never another
    folder (data/ itself, say) or a folder inside another bundle. ValueError naming the folder otherwise."""
    d = bundle(path)
    for parent in d.parents:
        if (parent / CARD).exists():
            raise ValueError(f"VAE bundle {d} would be inside the bundle {parent}; write it elsewhere")
    if d.exists() and not (d.is_dir() and ((d / CARD).exists() or not any(d.iterdir()))):
        raise ValueError(f"{d} exists and is not a VAE bundle (no {CARD}); choose another folder")


def _commit(d: Path, fill: Callable[[Path], dict]) -> dict:
    """fill(tmp) writes the members into a fresh temporary folder beside `d` and returns the card; the card,
    with every member's SHA-256 under "members", is written next, and the manifest (every member's SHA-256,
    the card's included) last; then the folder takes the name `d`. The previous bundle at `d` is moved aside
    only once the new one is complete, and deleted after the rename. On any exception (KeyboardInterrupt
    included) the temporary folder is removed and `d` is unchanged."""
    check_target(d)
    d.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=d.parent, prefix=f".{d.name}.tmp-"))
    old = None
    try:
        card = fill(tmp)
        card["members"] = {f.name: _sha256(f) for f in sorted(tmp.iterdir()) if f.name != CARD}
        _write_json(tmp / CARD, card)
        _write_manifest(tmp, {**card["members"], CARD: _sha256(tmp / CARD)})
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700 folders
        if d.exists():
            old = d.parent / f".{d.name}.old-{tmp.name.rsplit('-', 1)[-1]}"
            os.rename(d, old)
        try:
            os.rename(tmp, d)
        except BaseException:
            if old is not None:
                os.rename(old, d)
            raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    if old is not None:
        shutil.rmtree(old)
    return card


def _write_focus(folder: Path, sets: Sequence[torch.Tensor], L: int) -> None:
    for k, s in enumerate(sets):
        raw = np.asarray(s.numpy() if hasattr(s, "numpy") else s, dtype=np.float64)
        if raw.ndim != 2 or raw.shape[1] != L or len(raw) == 0:
            raise ValueError(f"focus set {k} has shape {raw.shape}: need (N >= 1, {L}) floats")
        if not np.isfinite(raw).all():
            raise ValueError(f"focus set {k} holds values that are not finite (NaN or infinite)")
        if np.abs(raw).max() > np.finfo(np.float32).max:
            raise ValueError(f"focus set {k} holds values beyond float32's range (|x| > 3.4e38): they would read back "
                             "as infinite")  # fmt: skip
        a = raw.astype(np.float32)
        np.savetxt(folder / f"focus_{k}.csv", a, fmt="%.7g", delimiter=",")


def save_vae(
    vae: VAE,
    path: str | Path,
    card: dict,
    history: dict | None = None,
    focus: Sequence[torch.Tensor] | None = None,
    focus_card: Mapping | None = None,
) -> dict:
    """Write a whole bundle (model.pt, card.json, manifest.json and, when given, history.json, recon.npz and
    the focus sets focus_<k>.csv) as a unit, replacing the bundle at `path` only once the new one is complete.
    Returns the card as written.

    The generated card fields: arch, config, latent_dim, latent_layout, params, prior variances, encoder
    variance convention, file name, size and SHA-256 of model.pt, "members" (the SHA-256 of every member) and,
    with focus sets, "focus": their files and counts, then the fields of `focus_card` (e.g. radius_px, px;
    selection, default FOCUS_SELECTION), and "numerics", the record of a training run (autograd, pybullet's
    frames). Fields of `card` (e.g. dataset, epochs, wall_time_s, validation, experiments) are kept and
    override nothing generated (a "numerics" of the caller's included).
    """
    cfg = vae.config
    K = cfg.n_objects
    if focus is not None and len(focus) != K:
        raise ValueError(f"save_vae: {len(focus)} focus sets for a model of {K} objects")

    def fill(tmp: Path) -> dict:
        save_checkpoint(vae, tmp / MODEL)
        full = {
            **jsonable(card),
            "arch": cfg.arch,
            "config": asdict(cfg),
            "latent_dim": cfg.latent_dim,
            "latent_layout": [f"obj{k}_{a}" for k in range(K) for a in "uv"] + [f"free{j}" for j in range(cfg.n_free)],
            "latent_units": "coordinates z = px / 16 - 1 (camera.pixels_to_latent); free latents unitless",
            "params": vae.n_params(),
            "prior_var_coord": cfg.prior_var_coord,
            "prior_var_free": cfg.prior_var_free,
            "encoder_variance": "log-variance: encode() returns (mu, logvar); sampling std = exp(logvar / 2)",
            "decoder_output": "raw unit-variance Gaussian mean, no output activation",
            "file": MODEL,
            "file_bytes": (tmp / MODEL).stat().st_size,
            "sha256": _sha256(tmp / MODEL),
            "numerics": numerics.record("autograd (training)", "pybullet"),
        }
        if history is not None:
            _write_json(
                tmp / HISTORY, jsonable({k: v for k, v in history.items() if k not in ("recon", "recon_truth")})
            )
            if history.get("recon"):
                arrays = {f"epoch_{e}": a for e, a in history["recon"].items()}
                arrays["truth"] = history["recon_truth"]
                np.savez_compressed(tmp / RECON, **arrays)
        if focus is not None:
            _write_focus(tmp, focus, cfg.latent_dim)
            full["focus"] = {"files": [f"focus_{k}.csv" for k in range(K)], "counts": [len(s) for s in focus],
                             "selection": FOCUS_SELECTION, **jsonable(dict(focus_card or {}))}  # fmt: skip
        return full

    return _commit(bundle(path), fill)


def save_focus(
    sets: Sequence[torch.Tensor],
    radii: Sequence[float],
    vae_path: str | Path | None = None,
    selection: str | None = None,
) -> dict:
    """Replace the focus sets of an existing bundle (default: the shipped one), as a unit: the verified
    members are copied into a new bundle with the new focus_<k>.csv files, a card with their radii (px),
    counts and hashes, and a new manifest. Returns the new card."""
    src = bundle(vae_path)
    card = verify(src)
    L = card["latent_dim"]
    if len(sets) != card["config"]["n_objects"]:
        raise ValueError(
            f"save_focus: {len(sets)} focus sets for {src}, which has {card['config']['n_objects']} objects"
        )

    def fill(tmp: Path) -> dict:
        for name in card["members"]:
            if not name.startswith("focus_"):
                shutil.copy2(src / name, tmp / name)
        _write_focus(tmp, sets, L)
        out = {k: v for k, v in card.items() if k != "members"}
        out["focus"] = {
            "files": [f"focus_{k}.csv" for k in range(len(sets))],
            "radius_px": [float(r) for r in radii],
            "counts": [len(s) for s in sets],
            "selection": selection or FOCUS_SELECTION,
        }
        return out

    return _commit(src, fill)


# --------------------------------------------------------------------------------------------------------
# Reading a bundle: every member checked against the manifest first, then the card against the manifest


def _missing(d: Path, path: str | Path | None) -> str:
    msg = f"VAE bundle {d} is missing"
    left = sorted(d.parent.glob(f".{d.name}.old-*")) if d.parent.exists() else []
    if left:
        msg += f" (an interrupted replacement left the previous bundle at {left[0]}: rename it back)"
    elif path is not None and Path(path).is_file():
        msg += f" ({path} is a single-file checkpoint of the earlier layout; bundles are folders)"
    return f"{msg}; {REGENERATE}"


def _present(p: Mapping[str, Path], path: str | Path | None) -> None:
    """The bundle folder and its card exist (FileNotFoundError naming the one that does not)."""
    if not p["dir"].is_dir():
        raise FileNotFoundError(_missing(p["dir"], path))
    if not p["card"].exists():
        raise FileNotFoundError(
            f"model card {p['card']} is missing (it belongs to the bundle {p['dir']}); {REGENERATE}"
        )


def _member_name(name) -> bool:
    """A file name of this folder (no separator, not "." or ".."), and not the manifest's own."""
    return isinstance(name, str) and name not in ("", ".", "..", MANIFEST) and "/" not in name and "\\" not in name


def _sha256_hex(x) -> bool:
    return isinstance(x, str) and len(x) == 64 and all(c in "0123456789abcdef" for c in x)


def _check_manifest(p: Mapping[str, Path]) -> dict[str, str]:
    """Every member named by the bundle's manifest.json exists and matches its SHA-256; returns the manifest's
    members (file name -> SHA-256, card.json and model.pt among them). ValueError naming the manifest when it
    is missing, unreadable, of another format, malformed or fails its own checksum, or naming the first member
    (in name order, so card.json before the others) whose hash differs; FileNotFoundError naming a missing
    member."""
    d = p["dir"]
    m = d / MANIFEST
    if not m.is_file():
        raise ValueError(
            f"manifest {m} is missing, so nothing covers the card of the bundle {d} (written before manifests, "
            f"or not by save_vae); {REGENERATE}; for a bundle whose files you trust, "
            f"aifpaper.vae.files.write_manifest('{d}') writes one"
        )
    try:
        manifest = json.loads(m.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"manifest {m} is unreadable ({type(err).__name__}: {err}); {REGENERATE}") from err
    fmt = manifest.get("format") if isinstance(manifest, dict) else None
    if type(fmt) is not int or fmt != MANIFEST_FORMAT:
        raise ValueError(
            f"manifest {m} has format {fmt!r}, but this version reads format {MANIFEST_FORMAT}; {REGENERATE}"
        )
    members = manifest.get("members")
    if not (
        isinstance(members, dict)
        and {CARD, MODEL} <= set(members)
        and all(_member_name(n) and _sha256_hex(h) for n, h in members.items())
    ):
        raise ValueError(
            f'manifest {m} is malformed ("members" must map file names of the bundle to 64 hex digits, '
            f"{CARD} and {MODEL} among them); {REGENERATE}"
        )
    if manifest.get("sha256") != _manifest_digest(manifest):
        raise ValueError(f"manifest {m} fails its own checksum (the file is corrupt or edited); {REGENERATE}")
    _check_members(d, members, f"the bundle's {MANIFEST}", "another bundle")
    return members


def _check_members(folder: Path, members: Mapping[str, str], who: str, other: str) -> None:
    """Every member (file name -> SHA-256) of the bundle `folder` is there with its bytes, in name order: a
    FileNotFoundError for a missing one, else a ValueError naming the file and `who` expects its hash (`other`:
    where a file with other bytes may come from)."""
    for name, want in sorted(members.items()):
        f = folder / name
        if not f.is_file():
            raise FileNotFoundError(f"{f} is missing (a member of the bundle {folder}); {REGENERATE}")
        got = _sha256(f)
        if got != want:
            raise ValueError(
                f"{f} has SHA-256 {got[:16]}..., but {who} expects {str(want)[:16]}... (the file is truncated, "
                f"corrupt, edited or from {other}); {REGENERATE}"
            )


def _parse_card(p: Mapping[str, Path]) -> dict:
    """card.json as a dict, its "config" in the current VAEConfig fields; no hash is checked here."""
    try:
        card = json.loads(p["card"].read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model card {p['card']} is unreadable ({err}); {REGENERATE}") from err
    if not isinstance(card, dict):
        raise ValueError(f"model card {p['card']} is not a JSON object; {REGENERATE}")
    if isinstance(card.get("config"), dict):
        card["config"] = upgrade_config(card["config"])
    return card


def _card_members(p: Mapping[str, Path], card: Mapping) -> dict[str, str]:
    """The card's "members" (file name -> SHA-256 of every member but the card and the manifest), checked for
    form: model.pt among them, with the card's own "sha256" of it."""
    members = card.get("members")
    if not isinstance(members, dict) or MODEL not in members:
        raise ValueError(f"model card {p['card']} lists no member hashes (written by an earlier version); {REGENERATE}")
    if not all(_member_name(n) and n != CARD for n in members):
        raise ValueError(f"model card {p['card']} lists member names that are not files of its bundle; {REGENERATE}")
    if members[MODEL] != card.get("sha256"):
        raise ValueError(f"model card {p['card']} disagrees with itself on the SHA-256 of {MODEL}; {REGENERATE}")
    return members


def read_card(path: str | Path | None = None) -> dict:
    """The model card of a bundle (default: the shipped data/ideal/), its "config" in the current VAEConfig
    fields (a card written in the earlier layout is translated, the file is left as it is). Read only after
    every member the manifest names, card.json among them, matches its SHA-256 (a damaged, edited or
    mismatched card is refused naming the file); `verify` also checks the card's own list of hashes."""
    return _read(path)[0]


def _read(path: str | Path | None) -> tuple[dict, dict[str, str]]:
    """(card, the manifest's members) of a bundle whose every member matches the manifest."""
    p = paths(path)
    _present(p, path)
    members = _check_manifest(p)
    return _parse_card(p), members


def verify(path: str | Path | None = None) -> dict:
    """Check a bundle (default: the shipped one) and return its card: manifest.json lists every member with
    its SHA-256, card.json included, and every listed file exists and matches; the card lists every member
    but itself ("members"), model.pt among them (and its "sha256"), with the manifest's hashes.
    FileNotFoundError / ValueError naming the first file that fails."""
    p = paths(path)
    card, manifest = _read(path)
    members = _card_members(p, card)
    if {**members, CARD: manifest[CARD]} != manifest:
        differ = sorted(n for n in {*members, *manifest} - {CARD} if members.get(n) != manifest.get(n))
        raise ValueError(
            f"model card {p['card']} and the bundle's {MANIFEST} disagree on the members {differ}; {REGENERATE}"
        )
    return card


def write_manifest(path: str | Path | None = None) -> dict:
    """Write manifest.json into an existing bundle written before manifests (the shipped bundles got theirs
    this way), and return it. The bundle must pass the checks of the earlier layout first: its card lists
    every member's SHA-256 and every listed file matches (ValueError / FileNotFoundError naming the first
    that fails); the manifest then covers those members and card.json as it is now, so run it only on a
    bundle whose card you trust. A bundle whose manifest checks out keeps it (returned unchanged); one whose
    manifest fails is refused (delete the manifest first only if you vouch for the files as they are)."""
    p = paths(path)
    _present(p, path)
    m = p["dir"] / MANIFEST
    if m.exists():
        try:
            _check_manifest(p)
        except (ValueError, FileNotFoundError) as err:
            raise ValueError(
                f"write_manifest: {m} exists and fails ({err}); delete it first only if you vouch for the "
                "bundle's files as they are now"
            ) from err
        return json.loads(m.read_text())
    card = _parse_card(p)
    members = _card_members(p, card)
    _check_members(p["dir"], members, f"its card {p['card'].name}", "another training run")
    return _write_manifest(p["dir"], {**members, CARD: _sha256(p["card"])})


def read_history(path: str | Path | None = None) -> dict:
    """The training history of a bundle (default: the shipped one), after checking the bundle."""
    p = paths(path)
    if HISTORY not in verify(path)["members"]:
        raise FileNotFoundError(f"VAE bundle {p['dir']} holds no {HISTORY}; {REGENERATE}")
    return json.loads(p["history"].read_text())


def read_recon(path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The stored reconstructions of a bundle ("epoch_<e>", "truth": uint8 (n, 3, H, W)), after checking it."""
    p = paths(path)
    if RECON not in verify(path)["members"]:
        raise FileNotFoundError(f"VAE bundle {p['dir']} holds no {RECON}; {REGENERATE}")
    with np.load(p["recon"]) as z:
        return {k: z[k] for k in z.files}


def load_vae(
    path: str | Path | None = None,
    expect_arch: str | None = None,
    expect_latent: int | None = None,
) -> VAE:
    """Load the model of a bundle written by save_vae (default: the shipped data/ideal/), in eval mode.

    path: the bundle folder or its model.pt (a condition's model: aifpaper.condition.vae(name)).

    Checks, each failing with a one-line error naming the file, what was expected and the fix: every member
    of the bundle, card.json included, matches its SHA-256 in manifest.json, and the card's own hashes agree
    (`verify`); model.pt loads (weights_only) and holds a config
    and a state dict; its arch ("compact" or "resnet", VAEConfig.arch) and latent size match the card and
    expect_arch / expect_latent.
    """
    p = paths(path)
    card = verify(path)
    try:
        blob = torch.load(p["pt"], map_location="cpu", weights_only=True)
        cfg = VAEConfig(**upgrade_config(blob["config"]))
        state = blob["state_dict"]
    except Exception as err:
        raise ValueError(
            f"VAE checkpoint {p['pt']} is unreadable ({type(err).__name__}: {err}); expected a dict with "
            f"'config' and 'state_dict' as written by aifpaper.vae.save_vae; {REGENERATE}"
        ) from err
    checks = [
        ("arch", cfg.arch, card.get("arch"), "its card"),
        ("latent size", cfg.latent_dim, card.get("latent_dim"), "its card"),
    ]
    if expect_arch is not None:
        checks.append(("arch", cfg.arch, expect_arch, "the caller"))
    if expect_latent is not None:
        checks.append(("latent size", cfg.latent_dim, expect_latent, "the caller"))
    for what, got, want, who in checks:
        if got != want:
            raise ValueError(f"VAE checkpoint {p['pt']} has {what} {got!r}, but {who} expects {want!r}; {REGENERATE}")
    vae = VAE(cfg)
    try:
        vae.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"VAE checkpoint {p['pt']} does not fit its config {cfg}: {err}; {REGENERATE}") from err
    vae.bundle = str(p["pt"].parent)  # where it came from: its own focus sets are there
    return vae.eval()


# --------------------------------------------------------------------------------------------------------
# Focus sets: encoder means of frames with one object near the image centre


def build_focus_sets(
    vae: VAE, frames, target_count: int = 500, max_fraction: float = 0.1
) -> tuple[list[torch.Tensor], list[float]]:
    """Encoder means of the frames whose object k is near the image centre, per object k.

    For each k the radius r_k (px) is the n-th smallest distance |proj_k - (W/2, H/2)|, n = min(target_count,
    ceil(max_fraction * N)) for N frames, so that about n frames (ties included) qualify. The cap keeps
    "centred" rare when N is small: without it, N <= target_count puts every frame into every set and all
    focus sets come out identical. Returns (sets: K float32 tensors (N_k, L), radii_px).
    """
    if not (0 < max_fraction <= 1):
        raise ValueError(f"build_focus_sets: max_fraction = {max_fraction!r} is outside (0, 1]")
    K = vae.config.n_objects
    centre = np.array(C.DEFAULT.c, dtype=np.float64)
    n = max(1, min(int(target_count), math.ceil(max_fraction * len(frames))))
    mu = encode_means(vae, frames)
    sets, radii = [], []
    for k in range(K):
        d = np.linalg.norm(frames.proj[:, k].astype(np.float64) - centre, axis=-1)
        r = float(np.sort(d)[n - 1])
        sets.append(mu[torch.from_numpy(d <= r)].float().clone())
        radii.append(r)
    return sets, radii


def load_focus(vae_path: str | Path | None = None) -> list[torch.Tensor]:
    """The focus sets of a bundle (default: the shipped one), after checking every member's hash against the
    manifest and the card (`verify`): K float32 tensors (N_k, L), K and L from the card."""
    p = paths(vae_path)
    card = verify(vae_path)
    K, L = card["config"]["n_objects"], card["latent_dim"]
    out = []
    for path in focus_paths(vae_path, K):
        if path.name not in card["members"]:
            raise FileNotFoundError(f"focus set {path} is missing (the bundle {p['dir']} lists none); {REGENERATE}")
        try:
            a = np.loadtxt(path, delimiter=",", dtype=np.float32, ndmin=2)
        except ValueError as err:
            raise ValueError(f"focus set {path} is unreadable ({err}); {REGENERATE}") from err
        if a.shape[1] != L:
            raise ValueError(
                f"focus set {path} has {a.shape[1]} columns, but {p['pt']} has latent size {L}; {REGENERATE}"
            )
        out.append(torch.from_numpy(a))
    return out
