//! The report's charts as inline SVG text, written here rather than by a plotting crate so
//! the output is small, deterministic (fixed number formats, no fonts embedded, no
//! scripts) and well-formed by construction: a [`Plot`] is a frame with ticks, grid,
//! axis labels and a title around lines, points and a legend in data coordinates.

use std::fmt::Write;

/// Distinct line colours (Tableau 10), one per tracker in input order.
pub const PALETTE: [&str; 10] =
    ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

/// Dash patterns, cycled after the palette (tracker 11 on is dashed).
const DASHES: [&str; 3] = ["", "6 3", "2 2"];

/// Colour and dash of the `i`-th series.
pub fn style(i: usize) -> (&'static str, &'static str) {
    (PALETTE[i % PALETTE.len()], DASHES[(i / PALETTE.len()) % DASHES.len()])
}

/// `s` with XML's special characters escaped (for text and attribute values).
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// One axis: its range, tick values and label.
#[derive(Clone, Debug)]
pub struct Axis {
    pub min: f64,
    pub max: f64,
    pub ticks: Vec<f64>,
    pub label: String,
}

impl Axis {
    /// `min..max` with ticks every `step`.
    pub fn stepped(min: f64, max: f64, step: f64, label: &str) -> Axis {
        let n = ((max - min) / step + 1e-9).floor() as usize;
        Axis { min, max, ticks: (0..=n).map(|i| min + i as f64 * step).collect(), label: label.into() }
    }

    /// A range covering `values` (padded by 5%), with about five round ticks.
    pub fn covering(values: impl IntoIterator<Item = f64>, label: &str) -> Axis {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.into_iter().filter(|v| v.is_finite()) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-12 {
            let d = if lo.abs() > 1e-12 { lo.abs() * 0.1 } else { 1.0 };
            (lo, hi) = (lo - d, hi + d);
        }
        let pad = 0.05 * (hi - lo);
        let (lo, hi) = (lo - pad, hi + pad);
        let raw = (hi - lo) / 5.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|&s| s >= raw).unwrap_or(10.0 * mag);
        let first = (lo / step).ceil() * step;
        let ticks = (0..).map(|i| first + i as f64 * step).take_while(|&t| t <= hi + 1e-9 * step).collect();
        Axis { min: lo, max: hi, ticks, label: label.into() }
    }
}

/// A tick value as short text (`0.25`, `10`, `1.5e-3`).
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if v.abs() >= 1e5 || v.abs() < 1e-3 {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Where the legend sits inside the plot area.
#[derive(Clone, Copy, Debug)]
pub enum Corner {
    TopRight,
    BottomLeft,
    BottomRight,
}

/// A chart being drawn; [`Plot::finish`] gives the `<svg>` element.
pub struct Plot {
    w: f64,
    h: f64,
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
    x: Axis,
    y: Axis,
    title: String,
    body: String,
    legend: Vec<(String, String, String)>,
    corner: Corner,
}

impl Plot {
    pub fn new(w: u32, h: u32, title: &str, x: Axis, y: Axis) -> Plot {
        Plot {
            w: w as f64,
            h: h as f64,
            left: 56.0,
            right: 14.0,
            top: 30.0,
            bottom: 44.0,
            x,
            y,
            title: title.into(),
            body: String::new(),
            legend: Vec::new(),
            corner: Corner::TopRight,
        }
    }

    /// Pixel x of data value `v` (clamped to the frame).
    pub fn px(&self, v: f64) -> f64 {
        let t = ((v - self.x.min) / (self.x.max - self.x.min)).clamp(0.0, 1.0);
        self.left + t * (self.w - self.left - self.right)
    }

    /// Pixel y of data value `v` (clamped to the frame).
    pub fn py(&self, v: f64) -> f64 {
        let t = ((v - self.y.min) / (self.y.max - self.y.min)).clamp(0.0, 1.0);
        self.h - self.bottom - t * (self.h - self.top - self.bottom)
    }

    /// A line through `pts` (data coordinates).
    pub fn line(&mut self, pts: &[(f64, f64)], colour: &str, width: f64, dash: &str) {
        if pts.is_empty() {
            return;
        }
        let mut d = String::new();
        for (i, &(x, y)) in pts.iter().enumerate() {
            let _ = write!(d, "{}{:.1},{:.1}", if i == 0 { "" } else { " " }, self.px(x), self.py(y));
        }
        let dash = if dash.is_empty() { String::new() } else { format!(" stroke-dasharray=\"{dash}\"") };
        let _ = writeln!(
            self.body,
            "<polyline points=\"{d}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{width}\"{dash}/>"
        );
    }

    /// A dot at (`x`, `y`), with an optional tooltip.
    pub fn dot(&mut self, x: f64, y: f64, r: f64, fill: &str, title: Option<&str>) {
        let (cx, cy) = (self.px(x), self.py(y));
        match title {
            Some(t) => {
                let _ = writeln!(
                    self.body,
                    "<circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"{r}\" fill=\"{fill}\"><title>{}</title></circle>",
                    esc(t)
                );
            }
            None => {
                let _ = writeln!(self.body, "<circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"{r}\" fill=\"{fill}\"/>");
            }
        }
    }

    /// A ring (unfilled circle) at (`x`, `y`) with a text label beside it.
    pub fn mark(&mut self, x: f64, y: f64, colour: &str, label: &str) {
        let (cx, cy) = (self.px(x), self.py(y));
        let _ = writeln!(
            self.body,
            "<circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"7\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" fill=\"{colour}\">{}</text>",
            cx + 9.0,
            cy - 6.0,
            esc(label)
        );
    }

    /// A horizontal bar from the axis' minimum to `x` at row `y` (data units), `height` px.
    pub fn hbar(&mut self, x: f64, y: f64, height: f64, fill: &str, label: &str) {
        let (x0, x1, cy) = (self.px(self.x.min.max(0.0)), self.px(x), self.py(y));
        let _ = writeln!(
            self.body,
            "<rect x=\"{x0:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{height:.1}\" fill=\"{fill}\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>",
            cy - height / 2.0,
            (x1 - x0).max(0.0),
            x1 + 4.0,
            cy + 4.0,
            esc(label)
        );
    }

    /// Adds a legend entry (drawn in the order added).
    pub fn legend(&mut self, label: &str, colour: &str, dash: &str) {
        self.legend.push((label.into(), colour.into(), dash.into()));
    }

    /// Widens the left margin to `px` (room for long tick names).
    pub fn margin_left(&mut self, px: f64) {
        self.left = px;
    }

    pub fn legend_at(&mut self, corner: Corner) {
        self.corner = corner;
    }

    /// Replaces the y axis' tick labels by names (for bar charts; ticks at 0, 1, ...).
    pub fn finish_with_names(self, names: &[String]) -> String {
        self.render(Some(names))
    }

    pub fn finish(self) -> String {
        self.render(None)
    }

    fn render(self, y_names: Option<&[String]>) -> String {
        let mut s = String::new();
        let (w, h) = (self.w, self.h);
        let _ = writeln!(
            s,
            "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" role=\"img\">"
        );
        let _ = writeln!(s, "<title>{}</title>", esc(&self.title));
        let _ = writeln!(s, "<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>");
        let (x0, x1, y0, y1) = (self.left, w - self.right, self.top, h - self.bottom);
        // grid and ticks
        for &t in &self.x.ticks {
            let x = self.px(t);
            let _ = writeln!(
                s,
                "<line x1=\"{x:.1}\" y1=\"{y0:.1}\" x2=\"{x:.1}\" y2=\"{y1:.1}\" stroke=\"#e4e4e4\"/>\n<text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"middle\">{}</text>",
                y1 + 15.0,
                tick_label(t)
            );
        }
        for (i, &t) in self.y.ticks.iter().enumerate() {
            let y = self.py(t);
            let label = match y_names {
                Some(n) => n.get(i).map(|n| esc(n)).unwrap_or_default(),
                None => tick_label(t),
            };
            let _ = writeln!(
                s,
                "<line x1=\"{x0:.1}\" y1=\"{y:.1}\" x2=\"{x1:.1}\" y2=\"{y:.1}\" stroke=\"#e4e4e4\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"end\">{label}</text>",
                x0 - 5.0,
                y + 4.0
            );
        }
        let _ = writeln!(
            s,
            "<rect x=\"{x0:.1}\" y=\"{y0:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#444\"/>",
            x1 - x0,
            y1 - y0
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"18\" font-size=\"13\" font-weight=\"bold\" text-anchor=\"middle\">{}</text>",
            (x0 + x1) / 2.0,
            esc(&self.title)
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"middle\">{}</text>",
            (x0 + x1) / 2.0,
            h - 8.0,
            esc(&self.x.label)
        );
        let _ = writeln!(
            s,
            "<text x=\"14\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"middle\" transform=\"rotate(-90 14 {:.1})\">{}</text>",
            (y0 + y1) / 2.0,
            (y0 + y1) / 2.0,
            esc(&self.y.label)
        );
        s.push_str(&self.body);
        if !self.legend.is_empty() {
            let rows = self.legend.len() as f64;
            let longest = self.legend.iter().map(|l| l.0.chars().count()).max().unwrap_or(0) as f64;
            let (lw, lh) = (36.0 + 6.6 * longest, 8.0 + 16.0 * rows);
            let (lx, ly) = match self.corner {
                Corner::TopRight => (x1 - lw - 6.0, y0 + 6.0),
                Corner::BottomLeft => (x0 + 6.0, y1 - lh - 6.0),
                Corner::BottomRight => (x1 - lw - 6.0, y1 - lh - 6.0),
            };
            let _ = writeln!(
                s,
                "<rect x=\"{lx:.1}\" y=\"{ly:.1}\" width=\"{lw:.1}\" height=\"{lh:.1}\" fill=\"white\" fill-opacity=\"0.9\" stroke=\"#999\"/>"
            );
            for (i, (label, colour, dash)) in self.legend.iter().enumerate() {
                let y = ly + 14.0 + 16.0 * i as f64;
                let dash = if dash.is_empty() { String::new() } else { format!(" stroke-dasharray=\"{dash}\"") };
                let _ = writeln!(
                    s,
                    "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"2.5\"{dash}/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>",
                    lx + 6.0,
                    y - 4.0,
                    lx + 28.0,
                    y - 4.0,
                    lx + 32.0,
                    y,
                    esc(label)
                );
            }
        }
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_ticks() {
        assert_eq!(esc("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(20.0), "20");
        let a = Axis::covering([3.0, 7.0], "v");
        assert!(a.min < 3.0 && a.max > 7.0);
        assert!(a.ticks.iter().all(|&t| t >= a.min && t <= a.max + 1e-9));
        assert!(a.ticks.len() >= 3);
        let s = Axis::stepped(0.0, 1.0, 0.2, "t");
        assert_eq!(s.ticks.len(), 6);
    }

    #[test]
    fn a_plot_maps_its_range_to_the_frame() {
        let p = Plot::new(400, 300, "t", Axis::stepped(0.0, 1.0, 0.5, "x"), Axis::stepped(0.0, 1.0, 0.5, "y"));
        assert_eq!(p.px(0.0), 56.0);
        assert_eq!(p.px(1.0), 400.0 - 14.0);
        assert_eq!(p.py(0.0), 300.0 - 44.0);
        assert_eq!(p.py(1.0), 30.0);
        // outside values are clamped to the frame
        assert_eq!(p.px(5.0), p.px(1.0));
        let svg = p.finish();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    }
}
