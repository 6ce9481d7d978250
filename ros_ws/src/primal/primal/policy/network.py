"""PRIMAL's actor-critic network (paper Section III-D, Fig. 4), with configurable widths.

observation (4, 10, 10) -> 3 x conv3x3 (conv1) -> maxpool 2 -> 3 x conv3x3 (conv2)
-> maxpool 2 -> conv2x2 (hidden - goal_features, no activation) -> ReLU
goal vector (3) -> fc goal_features (ReLU)
concat (hidden) -> fc hidden (ReLU) -> fc hidden -> + concat (residual) -> ReLU
-> LSTM (lstm) -> policy logits (5), value (1), blocking logit (1).

The valid-action prediction is a sigmoid of the policy logits, as in the
authors' code.  The paper's widths are conv1=128, conv2=256, hidden=512,
lstm=512 (4.9 M parameters); the config travels with every checkpoint.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from ..errors import InputError
from ..grid import NUM_ACTIONS
from ..observation import FOV, NUM_CHANNELS


@dataclass(frozen=True)
class NetConfig:
    conv1: int = 128
    conv2: int = 256
    goal_features: int = 12
    hidden: int = 512
    lstm: int = 512
    fov: int = FOV
    # The goal distance is divided by this before entering the network (1 = raw, as the paper).
    distance_scale: float = 1.0

    @classmethod
    def from_dict(cls, d: dict) -> "NetConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise InputError("network config", f"unknown fields {sorted(unknown)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


PAPER = NetConfig()


class PrimalNet(nn.Module):
    def __init__(self, config: NetConfig = PAPER):
        super().__init__()
        c = config
        if c.hidden <= c.goal_features:
            raise InputError("network config", f"hidden ({c.hidden}) must exceed goal_features ({c.goal_features})")
        self.config = c

        def stage(cin: int, cout: int) -> list[nn.Module]:
            return [
                nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(),
                nn.Conv2d(cout, cout, 3, padding=1), nn.ReLU(),
                nn.Conv2d(cout, cout, 3, padding=1), nn.ReLU(),
                nn.MaxPool2d(2),
            ]

        pooled = c.fov // 4  # spatial size after two 2x2 poolings (2 for a 10x10 view)
        self.conv = nn.Sequential(
            *stage(NUM_CHANNELS, c.conv1),
            *stage(c.conv1, c.conv2),
            nn.Conv2d(c.conv2, c.hidden - c.goal_features, pooled),
            nn.Flatten(),
            nn.ReLU(),
        )
        self.goal = nn.Sequential(nn.Linear(3, c.goal_features), nn.ReLU())
        self.fc1 = nn.Linear(c.hidden, c.hidden)
        self.fc2 = nn.Linear(c.hidden, c.hidden)
        self.lstm = nn.LSTMCell(c.hidden, c.lstm)
        self.policy = nn.Linear(c.lstm, NUM_ACTIONS)
        self.value = nn.Linear(c.lstm, 1)
        self.blocking = nn.Linear(c.lstm, 1)

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(batch, self.config.lstm)
        return z, z.clone()

    def features(self, maps: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
        """The LSTM's input for a batch of observations (no recurrence)."""
        v = vectors
        if self.config.distance_scale != 1.0:
            v = torch.cat([v[:, :2], v[:, 2:] / self.config.distance_scale], dim=1)
        x = torch.cat([self.conv(maps), self.goal(v)], dim=1)
        h = self.fc2(torch.relu(self.fc1(x)))
        return torch.relu(h + x)

    def heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.policy(h), self.value(h).squeeze(-1), self.blocking(h).squeeze(-1)

    def forward(self, maps, vectors, state):
        """One step: returns (policy logits, value, blocking logit, new LSTM state)."""
        h, c = self.lstm(self.features(maps, vectors), state)
        logits, value, blocking = self.heads(h)
        return logits, value, blocking, (h, c)

    def forward_sequence(self, maps, vectors, state, mask=None):
        """Unroll over time. ``maps`` (T, B, 4, fov, fov), ``vectors`` (T, B, 3).

        ``mask`` (T, B), when given, marks the steps that count: the
        convolutional features are computed for those only (padding of
        shorter episodes costs nothing), and the recurrent state is held
        where the mask is 0.
        Returns logits (T, B, 5), values (T, B), blocking logits (T, B), final state.
        """
        t_len, batch = maps.shape[:2]
        flat_maps, flat_vectors = maps.flatten(0, 1), vectors.flatten(0, 1)
        if mask is None:
            feats = self.features(flat_maps, flat_vectors).view(t_len, batch, -1)
        else:
            on = mask.flatten() > 0
            feats = torch.zeros(t_len * batch, self.config.hidden, dtype=maps.dtype)
            feats[on] = self.features(flat_maps[on], flat_vectors[on])
            feats = feats.view(t_len, batch, -1)
        h, c = state
        outs = []
        for t in range(t_len):
            h_new, c_new = self.lstm(feats[t], (h, c))
            if mask is not None:
                keep = mask[t].unsqueeze(1) > 0
                h_new, c_new = torch.where(keep, h_new, h), torch.where(keep, c_new, c)
            h, c = h_new, c_new
            outs.append(h)
        hs = torch.stack(outs)
        logits, value, blocking = self.heads(hs)
        return logits, value, blocking, (h, c)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
