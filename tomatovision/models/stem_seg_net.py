"""The stem-seg network: a 4-level U-Net on RGB-D (channels width x 1/2/4/6, BatchNorm + ReLU, bilinear
upsampling), built from torch blocks; module-level so that a model object pickles to worker processes."""
from __future__ import annotations

import torch
from torch import nn


def _block(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True),
                         nn.Conv2d(o, o, 3, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))


class UNet(nn.Module):
    def __init__(self, width: int = 16, n_out: int = 3, n_in: int = 4):
        super().__init__()
        c = [width, 2 * width, 4 * width, 6 * width]
        self.e1, self.e2, self.e3, self.e4 = _block(n_in, c[0]), _block(c[0], c[1]), _block(c[1], c[2]), _block(c[2], c[3])
        self.d3, self.d2, self.d1 = _block(c[3] + c[2], c[2]), _block(c[2] + c[1], c[1]), _block(c[1] + c[0], c[0])
        self.head = nn.Conv2d(c[0], n_out, 1)
        self.pool = nn.MaxPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        def up(t, ref):
            return nn.functional.interpolate(t, size=ref.shape[-2:], mode="bilinear", align_corners=False)

        e1 = self.e1(x)
        e2 = self.e2(self.pool(e1))
        e3 = self.e3(self.pool(e2))
        e4 = self.e4(self.pool(e3))
        d3 = self.d3(torch.cat([up(e4, e3), e3], 1))
        d2 = self.d2(torch.cat([up(d3, e2), e2], 1))
        d1 = self.d1(torch.cat([up(d2, e1), e1], 1))
        return self.head(d1)
