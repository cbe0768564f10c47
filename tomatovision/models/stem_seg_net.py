"""The stem-seg network: a U-Net on RGB-D (4 levels, channels width x 1/2/4/6; ``levels=6`` adds two coarser
ones, width x 8/8, so that the receptive field spans a whole fruit), BatchNorm + ReLU, bilinear upsampling,
built from torch blocks; module-level so that a model object pickles to worker processes."""
from __future__ import annotations

import torch
from torch import nn


def _block(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True),
                         nn.Conv2d(o, o, 3, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))


class UNet(nn.Module):
    def __init__(self, width: int = 16, n_out: int = 3, n_in: int = 4, levels: int = 4):
        super().__init__()
        if levels not in (4, 6):
            raise ValueError(f"levels must be 4 or 6, got {levels}")
        c = [width, 2 * width, 4 * width, 6 * width, 8 * width, 8 * width][:levels]
        self.levels = levels
        self.e1, self.e2, self.e3, self.e4 = _block(n_in, c[0]), _block(c[0], c[1]), _block(c[1], c[2]), _block(c[2], c[3])
        self.d3, self.d2, self.d1 = _block(c[3] + c[2], c[2]), _block(c[2] + c[1], c[1]), _block(c[1] + c[0], c[0])
        if levels == 6:
            self.e5, self.e6 = _block(c[3], c[4]), _block(c[4], c[5])
            self.d5, self.d4 = _block(c[5] + c[4], c[4]), _block(c[4] + c[3], c[3])
        self.head = nn.Conv2d(c[0], n_out, 1)
        self.pool = nn.MaxPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        def up(t, ref):
            return nn.functional.interpolate(t, size=ref.shape[-2:], mode="bilinear", align_corners=False)

        e1 = self.e1(x)
        e2 = self.e2(self.pool(e1))
        e3 = self.e3(self.pool(e2))
        e4 = self.e4(self.pool(e3))
        if self.levels == 6:
            e5 = self.e5(self.pool(e4))
            e6 = self.e6(self.pool(e5))
            e4 = self.d4(torch.cat([up(self.d5(torch.cat([up(e6, e5), e5], 1)), e4), e4], 1))
        d3 = self.d3(torch.cat([up(e4, e3), e3], 1))
        d2 = self.d2(torch.cat([up(d3, e2), e2], 1))
        d1 = self.d1(torch.cat([up(d2, e1), e1], 1))
        return self.head(d1)
