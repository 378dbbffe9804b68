"""What every picture of a run's map shares: the warehouse figure, the agents' colours and
the marks of pickups and deliveries."""
from __future__ import annotations

from collections.abc import Callable

from .plots import pyplot
from .runview import RunView

PICKUP, DELIVERY = "^", "v"
Progress = Callable[[int, int], None]  # (done, total)


def colours(n: int) -> list:
    """Distinct colours for up to 20 agents (tab10, tab20), a continuous map beyond."""
    plt = pyplot()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20" if n <= 20 else "turbo")
    return [cmap(i if n <= 20 else i / max(n - 1, 1)) for i in range(n)]


def map_figure(view: RunView, width: float, legend_share: float, dpi: int = 100,
               top: float = 0.0):
    """The warehouse in axes of fixed place (labels are placed against the final layout),
    `legend_share` of the width kept free on the right and `top` inches above."""
    plt = pyplot()
    inst = view.instance
    map_w = width * (1 - legend_share) - 0.5
    map_h = map_w * inst.grid.height / inst.grid.width
    fig_h = map_h + 0.5 + top
    fig = plt.figure(figsize=(width, fig_h), dpi=dpi)
    ax = fig.add_axes((0.45 / width, 0.35 / fig_h, map_w / width, map_h / fig_h))
    ax.imshow(inst.grid.blocked, cmap="Greys", vmin=0, vmax=1.6, origin="upper",
              extent=(-0.5, inst.grid.width - 0.5, inst.grid.height - 0.5, -0.5),
              interpolation="nearest")
    ax.set_xlim(-0.5, inst.grid.width - 0.5)
    ax.set_ylim(inst.grid.height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    return fig, ax
