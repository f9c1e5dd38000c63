"""Pure-numpy pictures of MAPF states and rollouts: PNG frames and GIF animations.

Walls are dark, free cells light with thin grid lines; agent ``i`` is a filled
circle in colour ``agent_color(i)`` labelled with its index, and its goal a
hollow square in the same colour (tinted inside, with the index), so an agent
resting on its goal shows as a circle framed by its square.

Example:
    >>> inst = seed_instance(2)  # doctest: +SKIP
    >>> env = MAPFEnv(inst.grid, inst.starts, inst.goals)  # doctest: +SKIP
    >>> rollout = env.rollout(64)  # doctest: +SKIP
    >>> render_rollout_gif(rollout, env, "rollout.gif")  # doctest: +SKIP
"""

from __future__ import annotations

import colorsys
from pathlib import Path
from typing import Sequence

import numpy as np

from .utils import atomic_path

#: Colours (RGB uint8) of the picture.
WALL_COLOR = (44, 50, 62)
WALL_LINE_COLOR = (56, 63, 77)
FREE_COLOR = (246, 245, 240)
GRID_LINE_COLOR = (214, 212, 204)
LABEL_COLOR = (255, 255, 255)
#: Matplotlib's tab10, by agent index; agents past 10 get golden-ratio hues.
TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
BLOCK_VALUE = 2.0  #: observation value of a block

# 5x7 bitmap digits, so labels need no font.
_DIGITS = {
    "0": ("01110", "10001", "10001", "10001", "10001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11110", "00001", "00001", "01110", "00001", "00001", "11110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
}
_GLYPHS = {k: np.array([[c == "1" for c in row] for row in v]) for k, v in _DIGITS.items()}


def agent_color(index: int) -> tuple[int, int, int]:
    """RGB colour of agent ``index``: tab10 order, then well-spread hues."""
    if index < len(TAB10):
        return TAB10[index]
    hue = (0.13 + 0.618034 * index) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.75, 0.85)
    return (round(r * 255), round(g * 255), round(b * 255))


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _blend(patch: np.ndarray, alpha: np.ndarray, color: Sequence[float]) -> None:
    """In place: ``patch = (1 - alpha) * patch + alpha * color`` on a float (h, w, 3) view."""
    a = alpha[..., None]
    patch *= 1.0 - a
    patch += a * np.asarray(color, dtype=np.float32)


def _disc(cell: int, radius: float) -> np.ndarray:
    """Anti-aliased coverage (cell, cell) of a disc centred in a cell's interior."""
    centre = (cell + 1) / 2.0  # interior spans [1, cell): the top/left pixel is the grid line
    yy, xx = np.mgrid[0:cell, 0:cell].astype(np.float32) + 0.5
    dist = np.hypot(yy - centre, xx - centre)
    return np.clip(radius + 0.5 - dist, 0.0, 1.0)


def _label_mask(cell: int, text: str, box: float) -> np.ndarray | None:
    """Float (cell, cell) mask of ``text`` in 5x7 digits, scaled to fit a centred ``box`` px square; None if too
    small."""
    width = 6 * len(text) - 1
    scale = int(min(box / width, box / 7))
    if scale < 1:
        return None
    glyphs = [np.kron(_GLYPHS[ch], np.ones((scale, scale), dtype=bool)) for ch in text]
    gap = np.zeros((7 * scale, scale), dtype=bool)
    parts = []
    for i, g in enumerate(glyphs):
        parts += [gap, g] if i else [g]
    label = np.concatenate(parts, axis=1)
    mask = np.zeros((cell, cell), dtype=np.float32)
    h, w = label.shape
    top, left = 1 + (cell - 1 - h) // 2, 1 + (cell - 1 - w) // 2
    mask[top : top + h, left : left + w] = label
    return mask


def _background(blocked: np.ndarray, cell: int) -> np.ndarray:
    """Float (H*cell, W*cell, 3) picture of walls and free cells with grid lines."""
    H, W = blocked.shape
    free = np.empty((cell, cell, 3), dtype=np.float32)
    free[:] = FREE_COLOR
    free[0, :] = free[:, 0] = GRID_LINE_COLOR
    wall = np.empty((cell, cell, 3), dtype=np.float32)
    wall[:] = WALL_COLOR
    wall[0, :] = wall[:, 0] = WALL_LINE_COLOR
    mask = np.kron(blocked, np.ones((cell, cell), dtype=bool))[..., None]
    img = np.where(mask, np.tile(wall, (H, W, 1)), np.tile(free, (H, W, 1)))
    # close the grid on the bottom and right edges
    img[-1, :] = np.where(mask[-1, :], WALL_LINE_COLOR, GRID_LINE_COLOR)
    img[:, -1] = np.where(mask[:, -1], WALL_LINE_COLOR, GRID_LINE_COLOR)
    return img


def render_frame(observation, positions, goals, height: int, width: int, cell: int = 32) -> np.ndarray:
    """Draw one unbatched MAPF state.

    Args:
        observation: the blocks, as a bool ``(H, W)`` grid (an env state's ``"grid"``) or as
            the ``(H*W,)`` / ``(H, W)`` seed encoding, whose blocks are its 2s (torch or numpy).
        positions: ``(n, 2)`` (row, col) agent cells.
        goals: ``(n, 2)`` (row, col) goal cells, in agent order.
        height: grid rows ``H``.
        width: grid columns ``W``.
        cell: pixels per grid cell (agent labels appear once they fit, from about 12).

    Returns:
        uint8 RGB image ``(H*cell, W*cell, 3)``.
    """
    obs = _np(observation)
    if obs.size != height * width:
        raise ValueError(f"observation has {obs.size} values, a {height}x{width} grid needs {height * width}")
    blocked = obs.reshape(height, width) if obs.dtype == bool else obs.reshape(height, width) == BLOCK_VALUE
    positions, goals = _np(positions).astype(np.int64), _np(goals).astype(np.int64)
    if positions.ndim != 2 or positions.shape[-1] != 2 or goals.shape != positions.shape:
        raise ValueError(f"positions and goals must both be (n, 2), got {positions.shape} and {goals.shape}")
    if cell < 4:
        raise ValueError(f"cell must be at least 4 pixels, got {cell}")
    img = _background(blocked, cell)

    border, inset = max(2, cell // 10), max(1, cell // 8)
    square = np.zeros((cell, cell), dtype=np.float32)
    square[1 + inset : cell - inset, 1 + inset : cell - inset] = 1.0
    inner = np.zeros_like(square)
    inner[1 + inset + border : cell - inset - border, 1 + inset + border : cell - inset - border] = 1.0
    radius = 0.37 * cell
    rim_disc, fill_disc = _disc(cell, radius), _disc(cell, radius - max(1.0, cell / 20))
    box = min(1.2 * radius, cell - 2 * (inset + border) - 2)

    def patch(rc):
        r, c = int(rc[0]), int(rc[1])
        return img[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]

    labels = [_label_mask(cell, str(i), box) for i in range(len(goals))]
    for i, g in enumerate(goals):
        color = np.asarray(agent_color(i), dtype=np.float32)
        p = patch(g)
        _blend(p, inner, 0.22 * color + 0.78 * np.asarray(FREE_COLOR, dtype=np.float32))
        _blend(p, square - inner, color)
        if labels[i] is not None:
            _blend(p, labels[i], 0.8 * color)
    for i, pos in enumerate(positions):
        color = np.asarray(agent_color(i), dtype=np.float32)
        p = patch(pos)
        _blend(p, rim_disc, 0.62 * color)
        _blend(p, fill_disc, color)
        if labels[i] is not None:
            _blend(p, labels[i], LABEL_COLOR)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_state(td, env, index: int | None = None, cell: int = 32) -> np.ndarray:
    """Draw the state in TensorDict ``td`` (keys ``observation``, ``positions``, ``goals``) of ``env``.

    Args:
        td: an env state, e.g. ``env.reset()``; if batched, element ``index`` (default 0) is drawn.
        env: the :class:`~mapf_torchrl.envs.MAPFEnv` (for ``height`` and ``width``).
        index: batch element of a batched ``td``.
        cell: pixels per grid cell.
    """
    if td.batch_dims:
        td = td[0 if index is None else index]
    if td.batch_dims:
        raise ValueError(f"render_state takes one state or a (B,) batch, got batch_size {tuple(td.batch_size)}")
    return render_frame(_blocks(td), td["positions"], td["goals"], env.height, env.width, cell)


def _blocks(td):
    """The ``"grid"`` of a state, or its seed-encoded ``"observation"`` for states without one."""
    return td["grid"] if "grid" in td.keys() else td["observation"]


def rollout_frames(rollout, height: int, width: int, index: int = 0, cell: int = 32) -> list[np.ndarray]:
    """Frames of an ``env.rollout(...)`` TensorDict: the first state, then each ``"next"`` state.

    Args:
        rollout: batch ``(B, T)`` (element ``index`` is drawn) or ``(T,)``.
        height: grid rows.
        width: grid columns.
        index: batch element of a ``(B, T)`` rollout.
        cell: pixels per grid cell.

    Returns:
        ``1 + t`` frames, ``t`` the first step whose ``("next", "done")`` is set (all ``T`` if none).
    """
    if rollout.batch_dims == 2:
        rollout = rollout[index]
    elif rollout.batch_dims != 1:
        raise ValueError(f"expected a (T,) or (B, T) rollout, got batch_size {tuple(rollout.batch_size)}")
    T = rollout.batch_size[0]
    obs, pos, goals = _np(_blocks(rollout)), _np(rollout["positions"]), _np(rollout["goals"])
    frames = [render_frame(obs[0], pos[0], goals[0], height, width, cell)]
    if "next" not in rollout.keys():
        return frames
    nxt = rollout["next"]
    n_obs, n_pos, n_goals = _np(_blocks(nxt)), _np(nxt["positions"]), _np(nxt["goals"])
    done = _np(nxt["done"]).reshape(T, -1).any(-1) if "done" in nxt.keys() else np.zeros(T, dtype=bool)
    for t in range(T):
        frames.append(render_frame(n_obs[t], n_pos[t], n_goals[t], height, width, cell))
        if done[t]:
            break
    return frames


def save_gif(frames: Sequence[np.ndarray], path, fps: float = 4) -> Path:
    """Write ``frames`` as a looping GIF at ``fps``, atomically (temp file in the same folder, then rename).

    Pillow merges consecutive identical frames into one (adding their durations),
    so a GIF may hold fewer frames than given while playing for as long.
    """
    import imageio.v3 as iio

    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("save_gif needs at least one frame")
    duration = 1000.0 / fps

    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=duration, loop=0)
    return Path(path)


def save_png(frame: np.ndarray, path) -> Path:
    """Write one frame as a PNG, atomically."""
    import imageio.v3 as iio

    frame = np.asarray(frame, dtype=np.uint8)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, frame, extension=".png")
    return Path(path)


def render_rollout_gif(rollout, env, path, index: int = 0, fps: float = 4, cell: int = 32) -> Path:
    """GIF of batch element ``index`` of ``env.rollout(...)`` (see :func:`rollout_frames`), written to ``path``."""
    return save_gif(rollout_frames(rollout, env.height, env.width, index=index, cell=cell), path, fps=fps)


__all__ = [
    "TAB10",
    "agent_color",
    "render_frame",
    "render_rollout_gif",
    "render_state",
    "rollout_frames",
    "save_gif",
    "save_png",
]
