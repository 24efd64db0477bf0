"""The GIF of Task 5: its frames' timing, its one palette, and the file.

Palette (``global_palette``): GIF frames hold at most 256 colours. One
palette serves all frames: a stack of up to ``PALETTE_SAMPLES`` frames spread
over the animation is quantized once (maximum coverage, no dithering) to at
most 254 colours, near-white entries are snapped to pure white so that the
background stays exactly (255, 255, 255), and every frame is mapped onto it
(``to_palette``) without dithering; against a full redraw the default
GIF's frames differ by 0.3 on average and at most ~15 (of 255). One index
stays free: Pillow's ``optimize`` uses it as the transparent colour of the
pixels that did not change since the previous frame, which keeps the file
small. The sample
frames are kept and reused, so no frame is drawn twice. Pillow writes the GIF
directly (one global colour table, the changed rectangle of every frame).

GIF timing: a frame delay is a whole number of centiseconds (``frame_delay_cs``);
the GIF stores ``10 * delay_cs`` ms per frame exactly (Pillow divides the ms by
10). By default a frame is ``skip dt`` long and ``default_skip`` picks ``skip``
so that this is a whole number of centiseconds: the GIF plays in real time.
Pillow merges two identical consecutive frames into one with the summed
delay; the time label (two decimals) makes frames at least 0.01 s apart
differ.
"""

from typing import NamedTuple

import numpy as np

from flexlink.base.files import atomic_write

MAX_FRAMES = 350  # keeps the GIF small and the rendering short
MIN_DELAY_CS = 2  # browsers play shorter GIF delays (0 or 1 cs) as 10 cs
PALETTE_SAMPLES = 16  # frames stacked to choose the GIF's palette
PALETTE_COLORS = 254  # quantized colours; with white at most 255, leaving one index for transparency
WHITE_SNAP = 252  # palette entries with every channel >= this become pure white


class Playback(NamedTuple):
    """The timing stored in a GIF file."""

    durations_ms: list  # one per frame
    total_s: float


def frame_indices(N, skip):
    """The samples shown: ``0, skip, 2 skip, ...`` and ``N - 1`` as the last. ``(n_frames,)`` ints."""
    k = np.arange(0, N, skip)
    return k if k[-1] == N - 1 else np.append(k, N - 1)


def default_skip(N, dt, max_frames=MAX_FRAMES):
    """The smallest ``K`` whose frame time ``K dt`` is a whole number (at least ``MIN_DELAY_CS``) of
    centiseconds with at most ``max_frames`` frames, so that the GIF can play in real time.

    When ``dt`` admits no such ``K``, the smallest one whose frame time rounds to centiseconds within 1 %.
    """
    for rel_tol in (1e-9, 0.01):
        for K in range(1, N + 1):
            centis = 100 * K * dt
            if (centis >= MIN_DELAY_CS * (1 - 1e-9) and abs(centis - round(centis)) <= rel_tol * centis
                    and len(frame_indices(N, K)) <= max_frames):
                return K
    return N  # a horizon too short for a real-time GIF: the first and the last sample


def frame_delay_cs(fps):
    """The GIF frame delay [cs] nearest to ``1 / fps``; ``fps`` in ``[GIF_MIN_FPS, GIF_MAX_FPS]`` (the
    configuration's range: ``AnimationSettings.fps``)."""
    return max(1, round(100 / fps))


def read_playback(path):
    """Frame durations stored in the GIF at ``path``, as Pillow reads them back."""
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(im)]
    return Playback(durations, sum(durations) / 1000)


def global_palette(images, colors=PALETTE_COLORS):
    """One palette image (mode ``"P"``) for all GIF frames, chosen from the RGB ``images``.

    The images are stacked and quantized to at most ``colors`` colours
    (maximum coverage, no dithering); entries with every channel at least
    ``WHITE_SNAP`` become pure white, so that the white background is mapped
    exactly onto (255, 255, 255) (Pillow looks colours up at 6 bits per
    channel: with (253, 253, 253) in the palette, white would map onto it);
    duplicates are dropped, and white is always present.
    """
    from PIL import Image

    mosaic = Image.fromarray(np.concatenate([np.asarray(im.convert("RGB")) for im in images]))
    quantized = mosaic.quantize(colors=colors, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE)
    used = np.unique(np.asarray(quantized))
    entries = np.asarray(quantized.getpalette("RGB"), dtype=np.uint8).reshape(-1, 3)[used]
    entries[np.all(entries >= WHITE_SNAP, axis=1)] = 255
    unique = list(dict.fromkeys(map(tuple, entries.tolist())))
    if (255, 255, 255) not in unique:
        unique.append((255, 255, 255))
    palette = Image.new("P", (1, 1))
    palette.putpalette([c for rgb in unique for c in rgb], "RGB")
    return palette


def to_palette(image, palette):
    """The RGB ``image`` mapped onto ``palette`` (nearest colours, no dithering): a ``"P"`` image."""
    from PIL import Image

    return image.quantize(palette=palette, dither=Image.Dither.NONE)


def write_gif(path, frames, durations_ms, palette):
    """Write the ``"P"`` ``frames`` (an iterable, consumed once) sharing ``palette`` to ``path`` atomically.

    ``durations_ms`` holds one delay per frame, multiples of 10 ms. The GIF
    has one global colour table and no local ones; Pillow writes the changed
    rectangle of every frame, with the unchanged pixels in it transparent
    (``optimize``; for the default GIF 0.39 MB instead of 1.04 MB, for 0.04 s
    more).
    """
    frames = iter(frames)
    first = next(frames)
    table = palette.getpalette("RGB")

    def write(fh):
        first.save(fh, format="GIF", save_all=True, append_images=frames, duration=list(durations_ms), loop=0,
                   optimize=True, palette=bytes(table), interlace=False)

    return atomic_write(path, write)


def sample_positions(n, count=PALETTE_SAMPLES):
    """Up to ``count`` frame positions spread evenly over ``n`` frames, the first and the last among them."""
    return sorted(set(np.linspace(0, n - 1, min(count, n)).round().astype(int).tolist()))
