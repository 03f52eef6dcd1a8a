"""The layout check of a figure drawn by fixed margins (arcgen.sim.panels): every label within the
figure, and no panel's labels over another panel or its labels, nor a figure-level text or legend
over any panel or its labels."""

from __future__ import annotations

import itertools

from matplotlib.figure import Figure
from matplotlib.transforms import Bbox


def boxes(fig: Figure, renderer: object) -> dict[int, list[Bbox]]:
    """The drawn labels of each panel (tick labels, axis labels, offset texts, title), in pixels."""
    out = {}
    for i, ax in enumerate(fig.axes):
        found = [ax.xaxis.get_tightbbox(renderer), ax.yaxis.get_tightbbox(renderer)]
        found += [t.get_window_extent(renderer) for t in (ax.title, ax._left_title, ax._right_title) if t.get_text()]
        out[i] = [b for b in found if b is not None and b.width > 0]
    return out


def assert_laid_out(fig: Figure) -> None:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = fig.bbox
    labels = boxes(fig, renderer)
    texts = [t.get_window_extent(renderer) for t in (fig._suptitle, *fig.texts)
             if t is not None and t.get_visible() and t.get_text()]
    texts += [legend.get_window_extent(renderer) for legend in fig.legends]
    for box in [*itertools.chain(*labels.values()), *texts]:
        assert frame.x0 - 0.5 <= box.x0 and box.x1 <= frame.x1 + 0.5, (box, frame)
        assert frame.y0 - 0.5 <= box.y0 and box.y1 <= frame.y1 + 0.5, (box, frame)
    for (i, a), (j, b) in itertools.permutations(labels.items(), 2):
        panel = fig.axes[j].bbox
        for box in a:
            assert not box.overlaps(panel), (i, j, box, panel)
            for other in b:
                assert not box.overlaps(other), (i, j, box, other)
    for box in texts:
        for ax, own in zip(fig.axes, labels.values()):
            assert not box.overlaps(ax.bbox), (box, ax.bbox)
            assert not any(box.overlaps(o) for o in own), box
