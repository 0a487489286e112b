"""The occupancy predictor: a compact UNet, stacked N times into one grouped network (the ensemble).

Input: the egocentric crop of the observed map, (3, H, W) class probabilities (unknown, occupied,
free), agent at cell (H//2, W//2) facing +col. Output: 3-class logits for the whole crop.

Size and resolution (chosen for a 2-core CPU): the 5 cm crop is average-pooled by `downsample`
(default 2 -> 80x80 cells of 10 cm), run through a UNet with `levels` (3) poolings and
`base_channels` (8) channels at the top, channels doubling per level up to `max_channels` (64), and
the logits are bilinearly upsampled back to the crop. Pooling costs little accuracy (walls are
10-20 cm thick; the observed input is blurry beyond a few metres anyway) and cuts compute ~4x; three
levels reach 10x10 cells of 80 cm at the bottleneck, so the receptive field spans the whole 8 m crop.
Base 8 rather than 16: the 4-member ensemble takes 12.7 instead of 29.8 ms on one thread, and trained
to early stopping it is as good on val hidden cells (86.6 % accuracy, 59.1 mean IoU, against 86.5 /
58.0 for base 16 cut short by the time budget).

The ensemble: every layer is a grouped convolution with groups = N, so member i owns channel block i
of every tensor. One forward pass over the input repeated N times gives all members' logits, which
is one call of a few large kernels instead of N Python-level passes. BatchNorm is per channel, so it
stays per member too. A 1-member `GroupedUNet` is a plain UNet; `pack_members` / `member` convert.

Weights are stored as safetensors with metadata (format, architecture, members, a sha256 of the
tensor payload, the training config and metrics); `load_weights` checks all of it.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

NUM_CLASSES = 3
FORMAT_NAME = "upen-occupancy-ensemble"
FORMAT_VERSION = "1"
DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "occupancy_ensemble.safetensors"


@dataclass(frozen=True)
class Architecture:
    """Hyper-parameters that fix the tensor shapes (stored in, and checked against, the weights file)."""

    in_channels: int = NUM_CLASSES
    num_classes: int = NUM_CLASSES
    base_channels: int = 8
    max_channels: int = 64
    levels: int = 3
    downsample: int = 2
    crop_shape: tuple[int, int] = (160, 160)

    def __post_init__(self):
        object.__setattr__(self, "crop_shape", tuple(int(v) for v in self.crop_shape))
        for name in ("in_channels", "num_classes", "base_channels", "max_channels", "levels", "downsample"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Architecture.{name} must be >= 1, got {getattr(self, name)}")
        factor = self.downsample * 2**self.levels
        if any(side % factor for side in self.crop_shape):
            raise ValueError(
                f"Architecture.crop_shape {self.crop_shape} must be divisible by "
                f"downsample * 2**levels = {factor}"
            )

    def channels(self) -> list[int]:
        """Channels per level, top (full resolution) to bottleneck."""
        return [min(self.base_channels * 2**i, self.max_channels) for i in range(self.levels + 1)]

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Architecture:
        return cls(**json.loads(text))


def _conv(cin: int, cout: int, members: int, kernel: int = 3) -> nn.Conv2d:
    return nn.Conv2d(members * cin, members * cout, kernel, padding=kernel // 2, groups=members, bias=False)


class _Block(nn.Module):
    """Two (grouped conv 3x3 -> BatchNorm -> ReLU)."""

    def __init__(self, cin: int, cout: int, members: int):
        super().__init__()
        self.layers = nn.Sequential(
            _conv(cin, cout, members), nn.BatchNorm2d(members * cout), nn.ReLU(inplace=True),
            _conv(cout, cout, members), nn.BatchNorm2d(members * cout), nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def _cat_per_member(a: torch.Tensor, b: torch.Tensor, members: int) -> torch.Tensor:
    """Concatenate channels member by member, keeping member i's channels in block i."""
    bsz, _, h, w = a.shape
    out = torch.cat([a.reshape(bsz, members, -1, h, w), b.reshape(bsz, members, -1, h, w)], dim=2)
    return out.reshape(bsz, -1, h, w)


class GroupedUNet(nn.Module):
    """N independent UNets packed into grouped convolutions.

    forward(x): x (B, N*in_channels, H, W), member i's input in channel block i -> logits
    (B, N, num_classes, H, W) at the crop resolution.
    """

    def __init__(self, arch: Architecture, members: int = 1):
        super().__init__()
        if members < 1:
            raise ValueError(f"GroupedUNet.members must be >= 1, got {members}")
        self.arch, self.members = arch, members
        ch = arch.channels()
        self.encoder = nn.ModuleList([_Block(arch.in_channels, ch[0], members)])
        self.encoder.extend(_Block(ch[i], ch[i + 1], members) for i in range(arch.levels))
        self.decoder = nn.ModuleList(
            _Block(ch[i + 1] + ch[i], ch[i], members) for i in reversed(range(arch.levels))
        )
        self.head = nn.Conv2d(members * ch[0], members * arch.num_classes, 1, groups=members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, arch = self.members, self.arch
        if x.ndim != 4 or x.shape[1] != n * arch.in_channels or tuple(x.shape[2:]) != arch.crop_shape:
            raise ValueError(
                f"GroupedUNet input must be (B, {n * arch.in_channels}, {arch.crop_shape[0]}, "
                f"{arch.crop_shape[1]}), got {tuple(x.shape)}"
            )
        h = F.avg_pool2d(x, arch.downsample) if arch.downsample > 1 else x
        skips = [self.encoder[0](h)]
        for block in self.encoder[1:]:
            skips.append(block(F.max_pool2d(skips[-1], 2)))
        h = skips.pop()
        for block in self.decoder:
            skip = skips.pop()
            h = F.interpolate(h, size=skip.shape[2:], mode="bilinear", align_corners=False)
            h = block(_cat_per_member(h, skip, n))
        logits = self.head(h)
        if arch.downsample > 1:
            logits = F.interpolate(logits, size=arch.crop_shape, mode="bilinear", align_corners=False)
        return logits.reshape(x.shape[0], n, arch.num_classes, *arch.crop_shape)


def init_model(arch: Architecture, seed: int) -> GroupedUNet:
    """A 1-member UNet initialised from its own torch generator (no global RNG state touched)."""
    model = GroupedUNet(arch, members=1)
    gen = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, nn.Conv2d):
                fan_in = module.weight[0].numel()
                module.weight.normal_(0.0, (2.0 / fan_in) ** 0.5, generator=gen)  # He init for ReLU
                if module.bias is not None:
                    module.bias.zero_()
    return model


def pack_members(models: list[GroupedUNet]) -> GroupedUNet:
    """Stack 1-member models into one N-member grouped model with identical outputs per member."""
    if not models:
        raise ValueError("pack_members needs at least one model")
    arch = models[0].arch
    if any(m.arch != arch or m.members != 1 for m in models):
        raise ValueError("pack_members: all models must be 1-member models of the same architecture")
    packed = GroupedUNet(arch, members=len(models))
    states = [m.state_dict() for m in models]
    # Every tensor's dim 0 is the (member-major) channel axis; scalars (BN step counters) are shared.
    merged = {k: torch.cat([s[k] for s in states]) if v.ndim else v.clone() for k, v in states[0].items()}
    packed.load_state_dict(merged)
    return packed


def member(model: GroupedUNet, index: int) -> GroupedUNet:
    """Member `index` of a grouped model as a 1-member model."""
    if not 0 <= index < model.members:
        raise ValueError(f"member index {index} out of range for {model.members} members")
    single = GroupedUNet(model.arch, members=1)
    n = model.members
    state = {
        k: (v.reshape(n, -1, *v.shape[1:])[index].clone() if v.ndim else v.clone())
        for k, v in model.state_dict().items()
    }
    single.load_state_dict(state)
    return single.train(model.training)


# ----------------------------------------------------------------------------------------------
# Weights I/O


def payload_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """sha256 over name, dtype, shape and bytes of every tensor, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous().cpu()
        digest.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_weights(model: GroupedUNet, path: str | Path, training: dict | None = None,
                 metrics: dict | None = None):
    """Write the grouped model as safetensors with architecture, members, checksum and provenance."""
    from safetensors.torch import save_file

    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    metadata = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "architecture": model.arch.to_json(),
        "members": str(model.members),
        "payload_sha256": payload_sha256(tensors),
        "training": json.dumps(training or {}, sort_keys=True, default=str),
        "metrics": json.dumps(metrics or {}, sort_keys=True, default=str),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file(tensors, str(tmp), metadata=metadata)
    tmp.chmod(0o644)  # a shipped file, readable by everyone
    tmp.replace(path)  # never leave a half-written weights file behind


def read_metadata(path: str | Path) -> dict[str, str]:
    """The metadata header of a weights file (raises a one-line error if it is not readable)."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file '{path}' does not exist")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as e:
        raise ValueError(
            f"weights file '{path}' is damaged or not a safetensors file ({_first_line(e)})"
        ) from None
    if meta.get("format") != FORMAT_NAME:
        raise ValueError(
            f"weights file '{path}' is not an {FORMAT_NAME} file (format={meta.get('format')!r})"
        )
    return meta


def load_weights(path: str | Path, expected: Architecture | None = None,
                 members: int | None = None) -> GroupedUNet:
    """Load a grouped model, checking format, architecture, member count, shapes and checksum."""
    from safetensors.torch import load_file

    path = Path(path)
    meta = read_metadata(path)
    arch, n = file_architecture(path, meta)
    if expected is not None and arch != expected:
        diff = [f"{k} {v!r} in file != {getattr(expected, k)!r} expected" for k, v in asdict(arch).items()
                if v != getattr(expected, k)]
        raise ValueError(f"weights file '{path}' has a different architecture: {'; '.join(diff)}")
    if members is not None and n != members:
        raise ValueError(f"weights file '{path}' has {n} ensemble members, the config asks for {members}")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise ValueError(f"weights file '{path}' is damaged or truncated ({_first_line(e)})") from None
    if payload_sha256(tensors) != meta.get("payload_sha256"):
        raise ValueError(f"weights file '{path}' is damaged: tensor checksum does not match its metadata")
    model = GroupedUNet(arch, members=n)
    expected_shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got_shapes = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected_shapes != got_shapes:
        bad = sorted(set(expected_shapes) ^ set(got_shapes)) or [
            k for k in expected_shapes if expected_shapes[k] != got_shapes[k]]
        raise ValueError(
            f"weights file '{path}' does not match its architecture metadata (tensor '{bad[0]}')"
        )
    model.load_state_dict(tensors)
    return model.eval()


def file_architecture(path: str | Path, meta: dict[str, str] | None = None) -> tuple[Architecture, int]:
    """(architecture, members) recorded in a weights file."""
    meta = read_metadata(path) if meta is None else meta
    try:
        return Architecture.from_json(meta["architecture"]), int(meta["members"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"weights file '{path}' has bad architecture metadata ({_first_line(e)})") from None


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


# ----------------------------------------------------------------------------------------------
# Inference


def fuse_batchnorm(model: GroupedUNet) -> GroupedUNet:
    """An inference copy with every BatchNorm folded into the conv before it (~10% faster on CPU)."""
    fused = copy.deepcopy(model).eval()
    for block in fused.modules():
        if isinstance(block, _Block):
            layers = block.layers
            for conv_i in (0, 3):
                layers[conv_i] = fuse_conv_bn_eval(layers[conv_i], layers[conv_i + 1])
                layers[conv_i + 1] = nn.Identity()
    return fused


class Ensemble:
    """Batched inference of a grouped ensemble: one forward call for all members.

    predict(crop (3, H, W) or (B, 3, H, W)) -> (N, 3, H, W) or (B, N, 3, H, W) float32 softmax
    probabilities (numpy in, numpy out; torch in, torch out).

    channels_last is off by default: interleaved timings of this grouped net on 2 threads showed no
    consistent gain at batch 1 (the pipeline's case): the grouped convolutions gain nothing from it.
    """

    def __init__(self, model: GroupedUNet, threads: int = 2, channels_last: bool = False):
        torch.set_num_threads(int(threads))
        self.model = fuse_batchnorm(model)
        self.channels_last = channels_last
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.members, self.arch = model.members, model.arch

    @torch.inference_mode()
    def logits(self, crops: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float32 -> (B, N, 3, H, W) logits."""
        x = crops.repeat(1, self.members, 1, 1)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.model(x)

    def predict(self, crop):
        as_numpy = not isinstance(crop, torch.Tensor)
        x = torch.as_tensor(np.asarray(crop, dtype=np.float32) if as_numpy else crop, dtype=torch.float32)
        single = x.ndim == 3
        expected = (self.arch.in_channels, *self.arch.crop_shape)
        if x.ndim not in (3, 4) or tuple(x.shape[-3:]) != expected:
            raise ValueError(
                f"Ensemble.predict: crop must be {expected} or (B, *{expected}), got {tuple(x.shape)}"
            )
        if not torch.isfinite(x).all():
            raise ValueError("Ensemble.predict: crop contains NaN or inf")
        with torch.inference_mode():
            probs = torch.softmax(self.logits(x[None] if single else x), dim=2).contiguous()
        probs = probs[0] if single else probs
        return probs.numpy() if as_numpy else probs


def architecture_from_config(predictor_cfg, mapping_cfg) -> Architecture:
    """The architecture the config asks for (fields the config does not set keep their defaults)."""
    return Architecture(
        base_channels=predictor_cfg.base_channels,
        downsample=predictor_cfg.downsample,
        crop_shape=tuple(mapping_cfg.crop_shape),
    )


def resolve_weights_path(weights: str) -> Path:
    return DEFAULT_WEIGHTS if weights == "default" else Path(weights)


def load_ensemble(config, channels_last: bool = False) -> Ensemble:
    """The ensemble a `Config` asks for: predictor.weights ('default' = the shipped file), checked."""
    pcfg = config.predictor
    path = resolve_weights_path(pcfg.weights)
    expected = architecture_from_config(pcfg, config.mapping)
    # max_channels / levels are not config fields: take them from the file, check the rest.
    meta_arch, _ = file_architecture(path)
    from_file = {"max_channels": meta_arch.max_channels, "levels": meta_arch.levels}
    expected = Architecture(**{**asdict(expected), **from_file})
    model = load_weights(path, expected=expected, members=pcfg.members)
    return Ensemble(model, threads=pcfg.threads, channels_last=channels_last)
