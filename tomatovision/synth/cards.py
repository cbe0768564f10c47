"""Building a dataset card (tomatovision.data.cards reads cards; generating one is the generator's job, so the
build lives here and ``tomatovision.data`` never imports ``tomatovision.synth``)."""
from __future__ import annotations

from pathlib import Path

from ..data.cards import cache_dir, card_protocol, read_card
from ..data.schema import ANNOTATIONS


def build_card(name: str, force: bool = False, progress: bool = True) -> tuple[Path, bool]:
    """Generate a card's dataset into the cache (atomically); returns (path, whether it was built now)."""
    from .generator import generate

    card = read_card(name)
    out = cache_dir() / card["name"]
    if (out / ANNOTATIONS).is_file() and not force:
        return out, False
    if "source" in card:  # real photos: imported, not generated
        from ..data.real_cards import build_real_card

        build_real_card(card, out, progress)
        return out, True
    gen = card["generator"]
    generate(out, int(card["frames"]), int(card["seed"]), gen.get("camera", "d405"), splits=card["splits"],
             z_range=tuple(gen.get("z_range", (0.15, 0.8))), noise_scale=float(gen.get("noise_scale", 1.0)),
             progress=progress, info={"card": card["name"]}, overwrite=True,
             label_protocol=card_protocol(card), style=str(gen.get("style", "v1")))
    return out, True
