"""The agents of a run moving along their planned moves: a GIF or a self-contained HTML page.

The GIF's still parts (map, targets, legend) are drawn once by matplotlib; each frame only
paints the agents' footprints and ids onto a copy with Pillow, so a few hundred frames (a
smooth picture: about a cell per frame) take seconds, not the half-minute that redrawing the
whole figure per frame took. The HTML page (inline SVG and JavaScript, no network)
interpolates between its frames in the browser.
"""
from __future__ import annotations

import html
import json
import os
from pathlib import Path

import numpy as np

from gcbha.scenarios.output import write_text, writing

from .mapfig import DELIVERY, PICKUP, Progress, colours, map_figure
from .runview import Move, RunView

MAX_FRAMES = 400
FPS = 16


def positions(view: RunView, times: np.ndarray) -> dict[int, np.ndarray]:
    """Anchor (x, y) of every agent at each time (time units), moving linearly within a move."""
    if view.moves is None:
        raise ValueError("animation: the file holds no plan (moves); give a plan or a report")
    return {a.id: _track(a.pos, view.moves.get(a.id, []), times / view.tick)
            for a in view.instance.agents}


def _track(start, moves: list[Move], ticks: np.ndarray) -> np.ndarray:
    xy = np.empty((len(ticks), 2))
    xy[:] = start
    for td, x0, y0, ta, x1, y1 in sorted(moves):
        during = (ticks >= td) & (ticks < ta)
        f = (ticks[during] - td) / (ta - td)
        xy[during, 0] = x0 + (x1 - x0) * f
        xy[during, 1] = y0 + (y1 - y0) * f
        xy[ticks >= ta] = (x1, y1)
    return xy


def frame_times(view: RunView, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Two frames per tick of the plan (so the fastest agent moves half a cell a frame),
    at most `max_frames`."""
    end = view.horizon
    n = int(min(max_frames, max(2, np.ceil(end / view.tick) * 2 + 1)))
    return np.linspace(0.0, end, n)


# --- GIF -------------------------------------------------------------------------------------
def animation_gif(view: RunView, path: Path, max_frames: int = MAX_FRAMES, fps: int = FPS,
                  progress: Progress | None = None) -> Path:
    from PIL import Image, ImageDraw

    times = frame_times(view, max_frames)
    track = positions(view, times)
    agents = view.instance.agents
    cols = colours(len(agents))
    background, to_pixels, cell = _still(view, cols)
    palette = _palette(background, cols)
    font = _font(max(8, min(12, int(cell * 1.6))))
    fills = [tuple(int(255 * v) for v in c[:3]) for c in cols]
    frames = []
    for k, t in enumerate(times):
        img = background.copy()
        draw = ImageDraw.Draw(img)
        for a, fill in zip(agents, fills):
            x, y = track[a.id][k]
            (x0, y0), (x1, y1) = to_pixels(x - 0.5, y - 0.5), to_pixels(x - 0.5 + a.size,
                                                                        y - 0.5 + a.size)
            draw.rectangle((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)), fill=fill,
                           outline=(0, 0, 0))
            draw.text((max(x0, x1) + 1, min(y0, y1) - 1), str(a.id), fill=(0, 0, 0), font=font,
                      anchor="lb", stroke_width=2, stroke_fill=(255, 255, 255))
        draw.text((6, 4), f"t = {t:6.1f}", fill=(0, 0, 0), font=_font(13))
        frames.append(img.quantize(palette=palette, dither=Image.Dither.NONE))
        if progress:
            progress(k + 1, len(times))
    with writing(path) as f:
        frames[0].save(f, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 / fps), loop=0)
    return path


def _still(view: RunView, cols):
    """The frame without agents as an RGB image, the data-to-pixel map, a cell's pixels."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from PIL import Image

    from .plots import pyplot

    agents = view.instance.agents
    fig, ax = map_figure(view, width=7.0, legend_share=0.2, dpi=96, top=0.3)
    for a, c in zip(agents, cols):
        for s in view.stops.get(a.id, []):
            ax.plot(*s.pos, PICKUP if s.kind == "pickup" else DELIVERY, ms=4, color=c,
                    alpha=0.7, mec="black", mew=0.3)
    handles = [Patch(facecolor="white", edgecolor="black", label="agent (id)"),
               Line2D([], [], ls="none", marker=PICKUP, color="grey", mec="black",
                      label="pickup"),
               Line2D([], [], ls="none", marker=DELIVERY, color="grey", mec="black",
                      label="delivery")]
    if len(agents) <= 20:
        handles += [Patch(facecolor=c, edgecolor="black", label=f"A{a.id}")
                    for a, c in zip(agents, cols)]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1),
              borderaxespad=0, frameon=False)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    height = rgb.shape[0]
    transform = ax.transData.transform
    pyplot().close(fig)

    def to_pixels(x: float, y: float) -> tuple[float, float]:
        px, py = transform((x, y))
        return float(px), float(height - py)

    cell = abs(to_pixels(1, 0)[0] - to_pixels(0, 0)[0])
    return Image.fromarray(rgb), to_pixels, cell


def _palette(background, cols):
    """One palette for every frame: the still's colours and the agents' (so the agents keep
    their colour exactly and frames are not re-quantised each on their own)."""
    from PIL import Image

    swatch = Image.new("RGB", (background.width, background.height + 8), (255, 255, 255))
    swatch.paste(background, (0, 0))
    for i, c in enumerate(cols):
        swatch.paste(tuple(int(255 * v) for v in c[:3]),
                     (i * 4 % background.width, background.height, i * 4 % background.width + 4,
                      background.height + 8))
    return swatch.quantize(colors=255, method=Image.Quantize.MEDIANCUT)


def _font(size: int):
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


# --- HTML ------------------------------------------------------------------------------------
def animation_html(view: RunView, path: Path, max_frames: int = MAX_FRAMES) -> Path:
    """A single file: the map as SVG, agent tracks as JSON, a small player in JavaScript that
    interpolates between frames."""
    from matplotlib.colors import to_hex

    inst = view.instance
    times = frame_times(view, max_frames)
    track = positions(view, times)
    cols = [to_hex(c) for c in colours(len(inst.agents))]
    blocked = []
    for y in range(inst.grid.height):  # run-length per row keeps the page small
        row, x = inst.grid.blocked[y], 0
        while x < inst.grid.width:
            if row[x]:
                x1 = x
                while x1 < inst.grid.width and row[x1]:
                    x1 += 1
                blocked.append(f'<rect x="{x - 0.5}" y="{y - 0.5}" width="{x1 - x}" '
                               f'height="1"/>')
                x = x1
            else:
                x += 1
    targets = "".join(
        f'<polygon points="{_triangle(s.pos, s.kind)}" fill="{c}" stroke="#000" '
        f'stroke-width="0.05" opacity="0.7"/>'
        for a, c in zip(inst.agents, cols) for s in view.stops.get(a.id, []))
    legend = "".join(f'<span class="sw" style="background:{c}"></span>A{a.id} '
                     for a, c in zip(inst.agents, cols))
    data = {"times": [round(float(t), 3) for t in times], "fps": FPS,
            "agents": [{"id": a.id, "size": a.size, "colour": c,
                        "xy": np.round(track[a.id], 3).tolist()}
                       for a, c in zip(inst.agents, cols)]}
    page = _HTML.format(title=html.escape(f"gcbha run: {view.algorithm or 'plan'}"),
                        x0=-0.5, y0=-0.5, w=inst.grid.width, h=inst.grid.height,
                        ph=int(640 * inst.grid.height / inst.grid.width), blocked="".join(blocked),
                        targets=targets, legend=legend,
                        data=json.dumps(data, separators=(",", ":")))
    write_text(path, page)
    return path


def _triangle(pos, kind: str) -> str:
    x, y = pos
    if kind == "pickup":  # ▲
        pts = ((x, y - 0.45), (x + 0.42, y + 0.35), (x - 0.42, y + 0.35))
    else:  # ▼
        pts = ((x - 0.42, y - 0.35), (x + 0.42, y - 0.35), (x, y + 0.45))
    return " ".join(f"{px:g},{py:g}" for px, py in pts)


_HTML = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:1em}} svg{{border:1px solid #999;background:#fff}}
#bar{{margin:.5em 0}} .sw{{display:inline-block;width:.8em;height:.8em;margin:0 .2em 0 .6em;
border:1px solid #000;vertical-align:middle}} #legend{{font-size:80%;max-width:640px}}</style>
</head>
<body><h3>{title}</h3>
<div id="bar"><button id="play">pause</button>
<input id="seek" type="range" min="0" step="any" value="0" style="width:420px">
<span id="t"></span></div>
<svg id="map" viewBox="{x0} {y0} {w} {h}" width="640" height="{ph}"
 preserveAspectRatio="xMinYMin meet">
<g fill="#444">{blocked}</g><g>{targets}</g><g id="agents"></g></svg>
<div id="legend">▲ pickup &nbsp; ▼ delivery &nbsp; ■ agent (id beside it):{legend}</div>
<script>
const D = {data};
const NS = "http://www.w3.org/2000/svg", g = document.getElementById("agents");
const seek = document.getElementById("seek"), label = document.getElementById("t");
const last = D.times.length - 1;
seek.max = last;
const marks = D.agents.map(a => {{
  const r = document.createElementNS(NS, "rect");
  r.setAttribute("width", a.size); r.setAttribute("height", a.size);
  r.setAttribute("fill", a.colour); r.setAttribute("stroke", "#000");
  r.setAttribute("stroke-width", "0.1"); g.appendChild(r);
  const t = document.createElementNS(NS, "text");
  t.textContent = a.id; t.setAttribute("font-size", "1.6"); t.setAttribute("fill", a.colour);
  t.setAttribute("stroke", "#fff"); t.setAttribute("stroke-width", "0.3");
  t.setAttribute("paint-order", "stroke"); g.appendChild(t);
  return [r, t]; }});
let f = 0, playing = true, before = null;
function show(at) {{
  const i = Math.min(Math.floor(at), last), j = Math.min(i + 1, last), u = at - i;
  D.agents.forEach((a, k) => {{
    const x = a.xy[i][0] * (1 - u) + a.xy[j][0] * u - 0.5;
    const y = a.xy[i][1] * (1 - u) + a.xy[j][1] * u - 0.5;
    marks[k][0].setAttribute("x", x); marks[k][0].setAttribute("y", y);
    marks[k][1].setAttribute("x", x + a.size + 0.1); marks[k][1].setAttribute("y", y);
  }});
  seek.value = at;
  label.textContent = "t = " + (D.times[i] * (1 - u) + D.times[j] * u).toFixed(1);
}}
function tick(now) {{
  if (playing && before !== null) {{ f = (f + (now - before) / 1000 * D.fps) % (last + 1); show(f); }}
  before = now; requestAnimationFrame(tick);
}}
document.getElementById("play").onclick = e => {{
  playing = !playing; e.target.textContent = playing ? "pause" : "play"; }};
seek.oninput = () => {{ f = +seek.value; show(f); }};
show(0); requestAnimationFrame(tick);
</script></body></html>
"""
