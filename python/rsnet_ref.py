"""Reference PyTorch RS-Net (SPEC.md §1): the interchange contract for the Rust engine.

State-dict layout:
    backbone.<torchvision densenet169 `features` keys>   (all blocks kept; the engine ignores
                                                          everything after denseblock2.denselayer12)
    reduce1.{weight,bias} reduce2.{weight,bias} fc1.{weight,bias} fc2.{weight,bias}
    head_terrain.{0,3,6}.{weight,bias}   head_friction.{0,3,6}.{weight,bias}   (optional)
"""
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision
import torchvision.transforms.functional as TF
from torchvision.transforms import InterpolationMode

import seeded

N_BANDS = 1550


def _feature_hw(input_size):
    h = (input_size + 2 * 3 - 7) // 2 + 1  # conv0 7x7 s2 p3
    h = (h + 2 * 1 - 3) // 2 + 1  # pool0 3x3 s2 p1
    h = h // 2  # transition1 avgpool 2x2 s2
    h = h - 2  # reduce1 3x3 p0
    h = h - 2  # reduce2 3x3 p0
    return h


def flatten_size(input_size):
    h = _feature_hw(input_size)
    return 9 * h * h


def _head(k):
    return nn.Sequential(
        nn.Linear(N_BANDS, 512), nn.GELU(), nn.Dropout(0.1),
        nn.Linear(512, 128), nn.GELU(), nn.Dropout(0.1),
        nn.Linear(128, k),
    )


class RSNet(nn.Module):
    def __init__(self, input_size=224, terrain_labels=None, friction=False):
        super().__init__()
        self.input_size = int(input_size)
        if terrain_labels is None:
            self.labels = None
        elif isinstance(terrain_labels, int):
            self.labels = [str(i) for i in range(terrain_labels)]
        else:
            self.labels = list(terrain_labels)
        self.backbone = torchvision.models.densenet169(weights=None).features
        self.reduce1 = nn.Conv2d(160, 64, kernel_size=3, stride=1, padding=0, bias=True)
        self.reduce2 = nn.Conv2d(64, 9, kernel_size=3, stride=1, padding=0, bias=True)
        self.fc1 = nn.Linear(flatten_size(self.input_size), N_BANDS)
        self.fc2 = nn.Linear(N_BANDS, N_BANDS)
        self.head_terrain = _head(len(self.labels)) if self.labels is not None else None
        self.head_friction = _head(1) if friction else None
        # Training only (python/train.py): negative slope of the ReLUs after reduce1, reduce2,
        # fc1 and fc2 while it is > 0. 0, the default and what every exported network runs, is
        # the reference's ReLU exactly.
        self.leak = 0.0

    def forward_all(self, x):
        b = self.backbone
        out = {}
        x = b.pool0(b.relu0(b.norm0(b.conv0(x))))
        out["stem"] = x
        x = b.denseblock1(x)
        x8 = b.transition1(x)
        out["x8"] = x8
        # denseblock2, layers 1..12, exactly like torchvision's _DenseBlock.forward
        features = [x8]
        new = None
        for i in range(1, 13):
            layer = getattr(b.denseblock2, "denselayer%d" % i)
            new = layer(features)
            features.append(new)
        xf = torch.cat([x8, new], 1)
        out["xf"] = xf
        act = F.relu if self.leak == 0.0 else (lambda t: F.leaky_relu(t, self.leak))
        y = act(self.reduce1(xf))
        y = act(self.reduce2(y))
        y = torch.flatten(y, 1)
        y = act(self.fc1(y))
        s = act(self.fc2(y))
        out["spectrum"] = s
        if self.head_terrain is not None:
            logits = self.head_terrain(s)
            out["terrain_logits"] = logits
            out["terrain_probs"] = torch.softmax(logits, dim=-1)
        if self.head_friction is not None:
            out["friction"] = self.head_friction(s).squeeze(-1)
        return out

    def forward(self, x):
        o = self.forward_all(x)
        return {k: o[k] for k in ("spectrum", "terrain_logits", "friction") if k in o}


def seeded_tensor(key, ref, seed):
    """The seeded-v1 value for state-dict entry `key` shaped like `ref` (torch tensor)."""
    v = seeded.seeded_value(key, tuple(ref.shape), seed)
    if v is None:
        return torch.zeros((), dtype=torch.int64)
    return torch.from_numpy(np.ascontiguousarray(v))


def seeded_state_dict(model, seed):
    """Fill every tensor of model.state_dict() with seeded-v1 values, load it, return it."""
    sd = {k: seeded_tensor(k, v, seed) for k, v in model.state_dict().items()}
    model.load_state_dict(sd, strict=True)
    return sd


def preprocess(pil_image, size=224):
    """Resize (bilinear, antialias) to size x size -> [0,1] tensor -> (x - 0.5) / 0.5. [3,H,W]."""
    img = pil_image.convert("RGB")
    img = TF.resize(img, [size, size], interpolation=InterpolationMode.BILINEAR, antialias=True)
    t = TF.to_tensor(img)
    return TF.normalize(t, mean=[0.5, 0.5, 0.5], std=[0.5, 0.5, 0.5])


def seeded_input(shape, seed=99, key="input"):
    """float32(2)*u - 1 over the flattened tensor, u = unit_f32(hash4(seed, fnv1a32(key), i, 0))."""
    n = int(np.prod(shape))
    u = seeded.uniform_stream(seed, key, n)
    v = np.float32(2) * u - np.float32(1)
    return torch.from_numpy(v.reshape(shape))


seeded.self_test()
