"""A pixel canvas for QA figures: matplotlib artists without Axes, text and images by PIL.

Measured here (matplotlib 3.11, Agg): an Axes costs ~10 ms to create and draw even without
ticks, a Text ~1 ms (glyph by glyph); a figure-level artist in pixel coordinates costs
~0.3 ms and a PIL string ~0.06 ms. So panels are plain pixel boxes with their own data
transform (:class:`Panel`), and every string is drawn by PIL on the rendered buffer
(:class:`Canvas`). Used by the pattern QA (``pipeline.reporting.qa``) and the lip-width QA
(``pipeline.reporting.lipwidth_qa``).
"""

from __future__ import annotations

import numpy as np

DPI = 100
THUMB_WIDTH_PX = 240  # the report's gallery


def _pt_px(size_pt: float) -> int:
    return max(1, int(round(size_pt * DPI / 72.0)))


_FONTS: dict = {}


def _font(size_pt: float, bold: bool = False, mono: bool = False):
    """PIL font of matplotlib's own DejaVu family (cached: paid once in the fork server)."""
    key = (size_pt, bold, mono)
    f = _FONTS.get(key)
    if f is None:
        from matplotlib import font_manager
        from PIL import ImageFont

        prop = font_manager.FontProperties(family="monospace" if mono else "sans-serif",
                                           weight="bold" if bold else "normal")
        f = _FONTS[key] = ImageFont.truetype(font_manager.findfont(prop), _pt_px(size_pt))
    return f


_RGB: dict = {}


def _rgb(colour) -> tuple:
    """Any matplotlib colour as PIL's (r, g, b)."""
    c = _RGB.get(colour)
    if c is None:
        from matplotlib.colors import to_rgb

        c = _RGB[colour] = tuple(int(round(255 * v)) for v in to_rgb(colour))
    return c


def nice_ticks(lo: float, hi: float, max_n: int = 7) -> np.ndarray:
    """At most ``max_n`` ticks at a 1-2-2.5-5 step inside [lo, hi] (a fixed locator's input)."""
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if np.isfinite(lo) else np.array([])
    raw = (hi - lo) / max(1, max_n - 1)
    mag = 10.0 ** np.floor(np.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw * (1 - 1e-9))
    ticks = np.arange(np.ceil(lo / step - 1e-9), np.floor(hi / step + 1e-9) + 1) * step
    return ticks + 0.0  # no -0.0


def tick_labels(ticks) -> list[str]:
    """Same number of decimals on every tick of an axis."""
    ticks = np.asarray(ticks, float)
    if len(ticks) < 2:
        return [f"{v:g}" for v in ticks]
    step = float(np.min(np.diff(ticks)))
    dec = 0
    while dec < 4 and abs(step * 10 ** dec - round(step * 10 ** dec)) > 1e-6:
        dec += 1
    return [f"{v:.{dec}f}" for v in ticks]


def _text_mask(s: str, font, anchor: str, rotate: bool = False):
    """``(coverage uint8 (h, w), dx, dy)``: the string's antialiased mask and the offset of
    its top left from the anchor point; ``rotate`` turns it to read upwards."""
    from PIL import Image, ImageDraw

    l, t, r, b = font.getbbox(s, anchor=anchor)
    m = Image.new("L", (max(1, r - l), max(1, b - t)), 0)
    ImageDraw.Draw(m).text((-l, -t), s, font=font, fill=255, anchor=anchor)
    if rotate:  # about the anchor point ("mm": the centre)
        m = m.transpose(Image.Transpose.ROTATE_90)
        return np.asarray(m), -m.width / 2, -m.height / 2
    return np.asarray(m), l, t


def _clip_to(rgba, x, y, h, w):
    """Slices of the canvas and of an (h, w) patch at (x, y) that overlap, or None."""
    H, W = rgba.shape[:2]
    x0, y0, x1, y1 = max(0, x), max(0, y), min(W, x + w), min(H, y + h)
    if x1 <= x0 or y1 <= y0:
        return None
    return (slice(y0, y1), slice(x0, x1)), (slice(y0 - y, y1 - y), slice(x0 - x, x1 - x))


def _paste(rgba, x, y, rgb):
    sl = _clip_to(rgba, x, y, *rgb.shape[:2])
    if sl:
        rgba[sl[0] + (slice(0, 3),)] = rgb[sl[1]][:, :, :3]


def _blend(rgba, x, y, mask, rgb):
    sl = _clip_to(rgba, x, y, *mask.shape)
    if sl:
        a = mask[sl[1]][:, :, None].astype(np.float32) / 255.0
        dst = rgba[sl[0] + (slice(0, 3),)]
        dst[...] = (dst * (1.0 - a) + np.asarray(rgb, np.float32) * a + 0.5).astype(np.uint8)


class Canvas:
    """A ``w_px`` x ``h_px`` figure; positions are pixels from the top left."""

    def __init__(self, w_px: int, h_px: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.w, self.h = int(w_px), int(h_px)
        self.fig = Figure(figsize=(self.w / DPI, self.h / DPI), dpi=DPI)
        FigureCanvasAgg(self.fig)
        self._texts = []  # (x, y, text, size_pt, colour, anchor, bold, mono, rotate)
        self._images = []  # (x, y, RGB uint8 array)
        # every panel's box and ticks, and every grid, in matplotlib pixels: one collection
        # each at the end (a collection costs ~0.4 ms to draw whatever its size)
        self.frame_segs, self.grid_segs = [], []

    def add(self, artist):
        self.fig.add_artist(artist)
        return artist

    def text(self, x, y, s, size_pt=8.0, colour="k", anchor="la", bold=False, mono=False,
             rotate=False):
        """``anchor`` as PIL's (``la`` left/ascender, ``mm`` centre, ``rm``, ``ms`` ...);
        ``rotate`` writes upwards, centred on (x, y). Drawn by PIL over the artists."""
        if s:
            self._texts.append((x, y, str(s), size_pt, colour, anchor, bold, mono, rotate))

    def lines_of_text(self, x, y, lines, size_pt=7.0, colour="k", mono=True, spacing=1.2):
        step = _pt_px(size_pt) * spacing
        for i, ln in enumerate(lines):
            self.text(x, y + i * step, ln, size_pt, colour, "la", mono=mono)

    def image(self, x, y, rgb):
        self._images.append((int(x), int(y), np.ascontiguousarray(rgb, dtype=np.uint8)))

    def pixels(self) -> np.ndarray:
        """Render the artists, then paste the images and blend in the strings: the Agg buffer
        as an (h, w, 4) RGBA array (no PIL image of the whole figure: copying one in and
        out costs more than all the strings)."""
        from matplotlib.collections import LineCollection
        from matplotlib.transforms import IdentityTransform

        if self.grid_segs:
            self.add(LineCollection(self.grid_segs, transform=IdentityTransform(),
                                    colors="#b0b0b0", linewidths=0.3, alpha=0.5, zorder=0.5))
        if self.frame_segs:
            self.add(LineCollection(self.frame_segs, transform=IdentityTransform(), colors="k",
                                    linewidths=0.8, zorder=2.5))
        self.fig.canvas.draw()
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        if not rgba.flags.writeable:
            rgba = rgba.copy()
        for x, y, a in self._images:
            _paste(rgba, x, y, a if a.ndim == 3 else np.repeat(a[:, :, None], 3, axis=2))
        for x, y, s, size, colour, anchor, bold, mono, rotate in self._texts:
            mask, dx, dy = _text_mask(s, _font(size, bold, mono), "mm" if rotate else anchor,
                                      rotate)
            _blend(rgba, int(round(x + dx)), int(round(y + dy)), mask, _rgb(colour))
        return rgba

    def png(self, rgba=None) -> bytes:
        """The figure as PNG: zlib level 1 and the "up" filter. Flat colours compress about
        as well at level 6 (+3 % size here); PIL's adaptive filter choice alone costs 25 ms.
        rgba: the rendered pixels when already at hand (``pixels`` renders once only)."""
        import cv2

        rgba = self.pixels() if rgba is None else rgba
        flt = getattr(cv2, "IMWRITE_PNG_FILTER", None)  # OpenCV >= 4.11
        if flt is None:
            import io

            from PIL import Image

            buf = io.BytesIO()
            Image.fromarray(rgba[:, :, :3]).save(buf, format="png", compress_level=1)
            return buf.getvalue()
        ok, data = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR),
                                [cv2.IMWRITE_PNG_COMPRESSION, 1, flt, cv2.IMWRITE_PNG_FILTER_UP])
        if not ok:
            raise RuntimeError("PNG encoding failed")
        return data.tobytes()

    def save(self, out_png, thumbnail=None, thumbnail_width_px: int = THUMB_WIDTH_PX):
        """Write the PNG, and a JPEG thumbnail ``thumbnail_width_px`` wide when a path is
        given (the report's gallery: 2 ms here instead of decoding the PNG there)."""
        from pipeline.atomic import atomic_path

        rgba = self.pixels()
        data = self.png(rgba)
        with atomic_path(out_png, suffix=".tmp.png") as tmp:
            tmp.write_bytes(data)
        if thumbnail:
            import cv2

            rgb = np.ascontiguousarray(rgba[:, :, :3])
            h, w = rgb.shape[:2]
            small = cv2.resize(rgb, (thumbnail_width_px, int(round(h * thumbnail_width_px / w))),
                               interpolation=cv2.INTER_AREA)
            ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, 90])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            with atomic_path(thumbnail, suffix=".tmp.jpg") as tmp:
                tmp.write_bytes(jpg.tobytes())


class Panel:
    """A plot box at ``box = (x0, y0, w, h)`` px (top left) with data limits ``xlim``,
    ``ylim``; artists are clipped to the box."""

    def __init__(self, cv: Canvas, box, xlim, ylim):
        from matplotlib.transforms import Bbox, BboxTransform

        self.cv = cv
        self.x0, self.y0, self.w, self.h = (float(v) for v in box)
        self.xlim = tuple(float(v) for v in xlim)
        self.ylim = tuple(float(v) for v in ylim)
        if not self.xlim[1] > self.xlim[0]:
            self.xlim = (self.xlim[0], self.xlim[0] + 1.0)
        if not self.ylim[1] > self.ylim[0]:
            self.ylim = (self.ylim[0] - 1.0, self.ylim[0] + 1.0)
        # matplotlib's display y is upwards
        self.box_mpl = Bbox.from_bounds(self.x0, cv.h - self.y0 - self.h, self.w, self.h)
        self.tr = BboxTransform(Bbox([[self.xlim[0], self.ylim[0]],
                                      [self.xlim[1], self.ylim[1]]]), self.box_mpl)

    # coordinates
    def px(self, x, y):
        """Data -> canvas pixels (top left origin)."""
        return (self.x0 + (x - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.w,
                self.y0 + (self.ylim[1] - y) / (self.ylim[1] - self.ylim[0]) * self.h)

    def data(self, x_px, y_px):
        """Canvas pixels -> data (inverse of :meth:`px`)."""
        return (self.xlim[0] + (x_px - self.x0) / self.w * (self.xlim[1] - self.xlim[0]),
                self.ylim[1] - (y_px - self.y0) / self.h * (self.ylim[1] - self.ylim[0]))

    def frac(self, fx, fy):
        """Box fraction (0, 0 bottom left) -> canvas pixels."""
        return self.x0 + fx * self.w, self.y0 + (1 - fy) * self.h

    # artists in data coordinates
    def _clip(self, artist):
        artist.set_clip_box(self.box_mpl)
        return self.cv.add(artist)

    def line(self, x, y, **kw):
        from matplotlib.lines import Line2D

        return self._clip(Line2D(np.asarray(x, float), np.asarray(y, float), transform=self.tr,
                                 **kw))

    def markers(self, x, y, marker="o", **kw):
        return self.line(x, y, marker=marker, ls="none", **kw)

    def segments(self, segs, **kw):
        from matplotlib.collections import LineCollection

        return self._clip(LineCollection(segs, transform=self.tr, **kw))

    def vlines(self, xs, **kw):
        lo, hi = self.ylim
        return self.segments([((x, lo), (x, hi)) for x in xs], **kw)

    def hline(self, y, **kw):
        return self.line(self.xlim, (y, y), **kw)

    def spans(self, starts, ends, colours, lo=None, hi=None, **kw):
        """Full-height (or ``lo``..``hi``) bands [start, end): one PolyCollection."""
        from matplotlib.collections import PolyCollection

        lo = self.ylim[0] if lo is None else lo
        hi = self.ylim[1] if hi is None else hi
        polys = [((a, lo), (b, lo), (b, hi), (a, hi)) for a, b in zip(starts, ends)]
        if not polys:
            return None
        return self._clip(PolyCollection(polys, transform=self.tr, facecolors=colours,
                                         linewidths=0, **kw))

    # text
    def text(self, x, y, s, **kw):
        self.cv.text(*self.px(x, y), s, **kw)

    def text_frac(self, fx, fy, s, **kw):
        self.cv.text(*self.frac(fx, fy), s, **kw)

    def title(self, s, size_pt=9.0, pad_px=4, **kw):
        self.cv.text(self.x0 + self.w / 2, self.y0 - pad_px, s, size_pt, anchor="md", **kw)

    def xlabel(self, s, size_pt=8.0, offset_px=18, **kw):
        """Below the tick labels (``offset_px`` from the box)."""
        self.cv.text(self.x0 + self.w / 2, self.y0 + self.h + offset_px, s, size_pt,
                     anchor="ma", **kw)

    def ylabel(self, s, size_pt=8.0, offset_px=34, **kw):
        self.cv.text(self.x0 - offset_px, self.y0 + self.h / 2, s, size_pt, rotate=True, **kw)

    def frame(self, xticks=(), yticks=(), xlabels=True, ylabels=True, grid="", size_pt=7.0,
              xtick_text=None, ytick_text=None):
        """Box, outward ticks at fixed locations, their labels and an optional grid
        (``"x"``, ``"y"``, ``"xy"``): segments of the canvas' two shared collections."""
        b = self.box_mpl
        eps = 1e-9
        xt = [v for v in np.asarray(xticks, float) if self.xlim[0] - eps <= v <= self.xlim[1] + eps]
        yt = [v for v in np.asarray(yticks, float) if self.ylim[0] - eps <= v <= self.ylim[1] + eps]
        xs = [self.tr.transform((v, self.ylim[0]))[0] for v in xt]
        ys = [self.tr.transform((self.xlim[0], v))[1] for v in yt]
        if "x" in grid:
            self.cv.grid_segs += [((x, b.y0), (x, b.y1)) for x in xs]
        if "y" in grid:
            self.cv.grid_segs += [((b.x0, y), (b.x1, y)) for y in ys]
        segs = self.cv.frame_segs
        segs.append(((b.x0, b.y0), (b.x1, b.y0), (b.x1, b.y1), (b.x0, b.y1), (b.x0, b.y0)))
        segs += [((x, b.y0), (x, b.y0 - 3.5)) for x in xs]
        segs += [((b.x0, y), (b.x0 - 3.5, y)) for y in ys]
        if xlabels and xt:
            for x, s in zip(xs, xtick_text or tick_labels(xt)):
                self.cv.text(x, self.cv.h - b.y0 + 5, s, size_pt, anchor="ma")
        if ylabels and yt:
            for y, s in zip(ys, ytick_text or tick_labels(yt)):
                self.cv.text(b.x0 - 5, self.cv.h - y, s, size_pt, anchor="rm")



def legend(p: Panel, entries, size_pt=6.0, rows=False):
    """Line samples and names at the top right: [(name, line kwargs)], side by side (right to
    left) or one per row (``rows``). Samples are artists, names strings."""
    def sample(x_px, y_px, kw):
        xa, yd = p.data(x_px - 20, y_px)
        xb, _ = p.data(x_px - 2, y_px)
        if kw.get("marker"):
            p.markers([(xa + xb) / 2], [yd], zorder=4, **kw)
        else:
            p.line([xa, xb], [yd, yd], zorder=4, **kw)

    font = _font(size_pt)
    step = _pt_px(size_pt) + 4
    if rows:
        x = p.x0 + p.w - 8 - max(font.getlength(n) for n, _ in entries)
        for k, (name, kw) in enumerate(entries):
            y = p.y0 + 8 + step / 2 + k * step
            p.cv.text(x, y, name, size_pt, anchor="lm")
            sample(x - 4, y, kw)
        return
    x, y = p.x0 + p.w - 6, p.y0 + 9
    for name, kw in reversed(entries):
        p.cv.text(x, y, name, size_pt, anchor="rm")
        x -= font.getlength(name) + 4
        sample(x, y, kw)
        x -= 20 + 12
