"""Colour mapping of per-vertex values and the legends that explain it.

Scalar fields (a task function g, the utility u, the GP variance) use viridis: perceptually uniform, readable
by colour-blind people and in greyscale. Several task functions shown at once ("overlay") give each task its
own hue, mixed into a neutral grey by that task's value, the strongest task winning at each vertex.
"""

from __future__ import annotations

import html

import numpy as np

# Viridis sampled at 9 evenly spaced stops (matplotlib's published values); linear interpolation between them
# stays within a few levels of the full 256-entry table.
_VIRIDIS_STOPS = np.array(
    [
        [68, 1, 84],
        [72, 40, 120],
        [62, 73, 137],
        [49, 104, 142],
        [38, 130, 142],
        [31, 158, 137],
        [53, 183, 121],
        [110, 206, 88],
        [253, 231, 37],
    ],
    dtype=np.float64,
)

# Distinct hues for overlaid tasks (Okabe-Ito, safe for colour-blind readers), cycled past eight tasks.
TASK_PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (213, 94, 0),
    (204, 121, 167),
    (0, 114, 178),
    (240, 228, 66),
    (120, 120, 120),
)
NEUTRAL = np.array([205.0, 205.0, 205.0])


def viridis(values: np.ndarray, vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """RGB colours (N, 3) uint8 of values (N,) mapped linearly from [vmin, vmax], clipped; NaN -> grey."""
    x = np.asarray(values, dtype=np.float64)
    span = vmax - vmin
    t = np.clip((x - vmin) / span, 0.0, 1.0) if span > 0 else np.zeros_like(x)
    pos = np.nan_to_num(t, nan=0.0) * (len(_VIRIDIS_STOPS) - 1)
    lo = np.minimum(np.floor(pos).astype(np.int64), len(_VIRIDIS_STOPS) - 2)
    frac = (pos - lo)[:, None]
    rgb = (1.0 - frac) * _VIRIDIS_STOPS[lo] + frac * _VIRIDIS_STOPS[lo + 1]
    rgb[np.isnan(x)] = NEUTRAL
    return np.round(rgb).astype(np.uint8)


def task_color(index: int) -> tuple[int, int, int]:
    """The overlay hue of the index-th task shown."""
    return TASK_PALETTE[index % len(TASK_PALETTE)]


def overlay_colors(values_by_task: dict[str, np.ndarray]) -> np.ndarray:
    """Colours (V, 3) uint8 showing several task functions at once.

    values_by_task: task name -> (V,) values in [0, 1], all on the same vertices (dict order = palette order).
    Each vertex takes the hue of its strongest task, mixed with grey in proportion to that task's value, so
    0 everywhere reads as plain grey and 1 as the pure task colour.
    """
    if not values_by_task:
        raise ValueError("overlay needs at least one task function")
    stack = np.clip(np.stack([np.asarray(v, dtype=np.float64) for v in values_by_task.values()]), 0.0, 1.0)
    strongest = np.argmax(stack, axis=0)
    strength = stack[strongest, np.arange(stack.shape[1])][:, None]
    hues = np.array([task_color(i) for i in range(len(values_by_task))], dtype=np.float64)
    return np.round((1.0 - strength) * NEUTRAL + strength * hues[strongest]).astype(np.uint8)


def _hex(rgb: np.ndarray | tuple[int, int, int]) -> str:
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def colorbar_html(title: str, vmin: float, vmax: float, n_ticks: int = 5, fmt: str = "{:.2f}") -> str:
    """An HTML legend: a horizontal viridis bar from vmin to vmax with n_ticks labelled values."""
    stops = ", ".join(
        f"{_hex(c)} {100 * i / (len(_VIRIDIS_STOPS) - 1):.1f}%" for i, c in enumerate(_VIRIDIS_STOPS)
    )
    ticks = "".join(f"<span>{html.escape(fmt.format(v))}</span>" for v in np.linspace(vmin, vmax, n_ticks))
    return (
        f'<div style="font-size:0.85em;margin:4px 0 8px 0"><div style="font-weight:600">{html.escape(title)}'
        f'</div><div style="height:14px;border-radius:3px;background:linear-gradient(to right, {stops})">'
        f'</div><div style="display:flex;justify-content:space-between">{ticks}</div></div>'
    )


def overlay_legend_html(task_names: list[str]) -> str:
    """An HTML legend for overlay_colors: one swatch per task (grey = value 0, full colour = value 1)."""
    rows = "".join(
        f'<div style="display:flex;align-items:center;gap:6px"><span style="display:inline-block;width:14px;'
        f"height:14px;border-radius:3px;background:linear-gradient(to right, {_hex(NEUTRAL)}, "
        f'{_hex(task_color(i))})"></span>{html.escape(name)}</div>'
        for i, name in enumerate(task_names)
    )
    return (
        '<div style="font-size:0.85em;margin:4px 0 8px 0"><div style="font-weight:600">Tasks overlaid '
        f"(grey = 0, colour = 1)</div>{rows}</div>"
    )
