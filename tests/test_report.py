"""observer.report: the block diagram (Fig. 13) is drawn properly."""

from __future__ import annotations

from PIL import Image

from observer.report import _fig_scheme, _plt


def test_scheme_text_inside_boxes_and_input_arrows(tmp_path, monkeypatch):
    plt = _plt()
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    path = _fig_scheme(plt, tmp_path)
    fig = figs[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    boxed = [t for t in ax.texts if t.get_bbox_patch() is not None]
    assert len(boxed) == 3  # engine, observer, P-omega
    for t in boxed:
        text = t.get_window_extent(renderer)
        box = t.get_bbox_patch().get_window_extent(renderer)
        # the text lies inside its box with at least 2 px to spare on each side
        assert box.x0 + 2 <= text.x0 and text.x1 <= box.x1 - 2, t.get_text()
        assert box.y0 + 2 <= text.y0 and text.y1 <= box.y1 - 2, t.get_text()
    # boxes do not overlap one another
    ext = sorted((t.get_bbox_patch().get_window_extent(renderer) for t in boxed),
                 key=lambda b: b.x0)
    assert all(a.x1 < b.x0 for a, b in zip(ext, ext[1:], strict=False))
    labels = " ".join(t.get_text() for t in ax.texts)
    assert "P_gas" in labels and "T_load" in labels and "T_fe" in labels
    # P_gas / T_load reach all three blocks: three arrows drawn from the input label
    inputs = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None
              and t.arrow_patch.get_linestyle() == "--"]
    assert len(inputs) == 3
    monkeypatch.undo()
    plt.close(fig)
    with Image.open(path) as im:
        assert im.size[0] >= 800
