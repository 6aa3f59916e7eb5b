//! Figures as self-contained SVG (no font or plotting library needed): the
//! reconstruction-error curve of Fig. 4.

/// A line chart of `(x, y)` points with axes, ticks and labels, as SVG text.
pub fn line_chart_svg(points: &[(f64, f64)], title: &str, x_label: &str, y_label: &str) -> String {
    let (w, h, left, right, top, bottom) = (640.0, 400.0, 70.0, 20.0, 40.0, 55.0);
    let finite: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let (mut x0, mut x1) = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (_, mut y1) = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if finite.is_empty() {
        (x0, x1, y1) = (0.0, 1.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let y0 = 0.0;
    // A "nice" upper bound and tick step on y.
    let raw = (y1 - y0).max(1e-9) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    y1 = (y1 / step).ceil() * step;
    let px = |x: f64| left + (x - x0) / (x1 - x0) * (w - left - right);
    let py = |y: f64| h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"13\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    s.push_str(&format!(
        "<text x=\"{}\" y=\"24\" text-anchor=\"middle\" font-size=\"15\">{}</text>\n",
        w / 2.0,
        escape(title)
    ));
    // Axes.
    s.push_str(&format!(
        "<path d=\"M{l} {t} V{b} H{r}\" stroke=\"black\" fill=\"none\"/>\n",
        l = left,
        t = top,
        b = h - bottom,
        r = w - right
    ));
    let mut y = y0;
    while y <= y1 + 1e-9 * step {
        s.push_str(&format!(
            "<line x1=\"{a}\" x2=\"{b}\" y1=\"{c}\" y2=\"{c}\" stroke=\"#ddd\"/><text x=\"{d}\" y=\"{e}\" text-anchor=\"end\">{y}</text>\n",
            a = left,
            b = w - right,
            c = py(y),
            d = left - 6.0,
            e = py(y) + 4.0,
            y = trim(y)
        ));
        y += step;
    }
    for (x, _) in &finite {
        s.push_str(&format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
            px(*x),
            h - bottom + 18.0,
            trim(*x)
        ));
    }
    s.push_str(&format!(
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
        (left + w - right) / 2.0,
        h - 12.0,
        escape(x_label)
    ));
    s.push_str(&format!(
        "<text transform=\"translate(18 {}) rotate(-90)\" text-anchor=\"middle\">{}</text>\n",
        (top + h - bottom) / 2.0,
        escape(y_label)
    ));
    let path: Vec<String> = finite
        .iter()
        .enumerate()
        .map(|(i, (x, y))| {
            format!(
                "{}{:.2} {:.2}",
                if i == 0 { "M" } else { "L" },
                px(*x),
                py(*y)
            )
        })
        .collect();
    s.push_str(&format!(
        "<path d=\"{}\" stroke=\"#1f77b4\" stroke-width=\"2\" fill=\"none\"/>\n",
        path.join(" ")
    ));
    for (x, y) in &finite {
        s.push_str(&format!(
            "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"3.5\" fill=\"#1f77b4\"><title>{} → {:.3}</title></circle>\n",
            px(*x),
            py(*y),
            trim(*x),
            y
        ));
    }
    s.push_str("</svg>\n");
    s
}

fn trim(v: f64) -> String {
    let t = format!("{v:.3}");
    t.trim_end_matches('0').trim_end_matches('.').to_owned()
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chart_places_points_inside_the_plot_area_in_order() {
        let svg = line_chart_svg(&[(2.0, 10.0), (5.0, 4.0), (20.0, 1.5)], "a < b", "dz", "mm");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &lt; b"));
        assert_eq!(svg.matches("<circle").count(), 3);
        // The first point is at the left edge, the last at the right edge.
        assert!(svg.contains("cx=\"70.00\"") && svg.contains("cx=\"620.00\""));
        // The y axis starts at 0 and its top tick covers the largest value.
        assert!(svg.contains(">0</text>") && svg.contains(">10</text>"));
    }
}
