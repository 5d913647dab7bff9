//! Loss curves as a PNG: every series on a log-scale y axis over the step, with tick labels
//! and a legend drawn in a built-in 3x5 pixel font (no font files, no system libraries).

use std::path::Path;

use crate::error::ModelError;

const W: usize = 900;
const H: usize = 520;
const LEFT: usize = 70;
const RIGHT: usize = 20;
const TOP: usize = 20;
const BOTTOM: usize = 50;
const SCALE: usize = 2;

const COLORS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// One named curve of `(step, value)` points.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            px: vec![255; W * H * 3],
        }
    }
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.set(
                (x0 + (x1 - x0) * t).round() as i64,
                (y0 + (y1 - y0) * t).round() as i64,
                c,
            );
        }
    }
    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        for dy in 0..SCALE {
                            for dx in 0..SCALE {
                                self.set(
                                    (x + (k * 4 + col) * SCALE + dx) as i64,
                                    (y + row * SCALE + dy) as i64,
                                    c,
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

/// 3x5 glyphs, rows top to bottom, 3 bits each (MSB left). Unknown characters are blank.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_lowercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 3, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '_' => [0, 0, 0, 0, 7],
        '/' => [1, 1, 2, 4, 4],
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        _ => [0; 5],
    }
}

fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().floor();
    if (-3.0..4.0).contains(&e) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

/// Draw `series` (only finite, positive values; log y) to `path`.
pub fn write_loss_plot(path: &Path, title: &str, series: &[Series]) -> Result<(), ModelError> {
    let mut c = Canvas::new();
    let pts = || {
        series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.0.is_finite() && p.1.is_finite() && p.1 > 0.0)
    };
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y.log10());
        y1 = y1.max(y.log10());
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, -1.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let pw = (W - LEFT - RIGHT) as f64;
    let ph = (H - TOP - BOTTOM) as f64;
    let map = |x: f64, ly: f64| {
        (
            LEFT as f64 + (x - x0) / (x1 - x0) * pw,
            TOP as f64 + (1.0 - (ly - y0) / (y1 - y0)) * ph,
        )
    };
    let grid = [225, 225, 225];
    let ink = [40, 40, 40];
    // Decades and their 2x / 5x lines.
    let mut d = y0;
    while d <= y1 {
        for m in [1.0f64, 2.0, 5.0] {
            let ly = d + m.log10();
            if ly > y1 + 1e-9 {
                continue;
            }
            let (_, py) = map(x0, ly);
            c.line((LEFT as f64, py), ((W - RIGHT) as f64, py), grid);
            if m == 1.0 {
                let label = tick_label(10f64.powf(d));
                c.text(4, (py as usize).saturating_sub(5), &label, ink);
            }
        }
        d += 1.0;
    }
    for i in 0..=5 {
        let x = x0 + (x1 - x0) * i as f64 / 5.0;
        let (px, _) = map(x, y0);
        c.line((px, TOP as f64), (px, (H - BOTTOM) as f64), grid);
        let label = format!("{}", x.round() as i64);
        c.text(
            (px as usize).saturating_sub(label.len() * 4),
            H - BOTTOM + 8,
            &label,
            ink,
        );
    }
    c.line(
        (LEFT as f64, (H - BOTTOM) as f64),
        ((W - RIGHT) as f64, (H - BOTTOM) as f64),
        ink,
    );
    c.line(
        (LEFT as f64, TOP as f64),
        (LEFT as f64, (H - BOTTOM) as f64),
        ink,
    );
    c.text(
        LEFT,
        H - 18,
        &format!("{title}   x: step   y: loss (log)"),
        ink,
    );
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let mut last: Option<(f64, f64)> = None;
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite() && y > 0.0) {
                last = None;
                continue;
            }
            let p = map(x, y.log10());
            if let Some(q) = last {
                c.line(q, p, color);
            } else {
                c.set(p.0 as i64, p.1 as i64, color);
            }
            last = Some(p);
        }
        let ly = TOP + 6 + i * 14;
        c.line(
            ((W - RIGHT - 190) as f64, (ly + 4) as f64),
            ((W - RIGHT - 170) as f64, (ly + 4) as f64),
            color,
        );
        c.text(W - RIGHT - 164, ly, &s.name, ink);
    }
    encode_png(path, &c.px)
}

fn encode_png(path: &Path, rgb: &[u8]) -> Result<(), ModelError> {
    let io = |source| ModelError::RunIo {
        path: path.to_path_buf(),
        source,
    };
    let png_err = |e: png::EncodingError| ModelError::RunState {
        path: path.to_path_buf(),
        reason: format!("PNG encoding failed: {e}"),
    };
    let mut tmp = path.as_os_str().to_os_string();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let file = std::fs::File::create(&tmp).map_err(io)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_decodable_png_with_the_curve_drawn() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("loss.png");
        let series = vec![
            Series {
                name: "total".into(),
                points: (0..100)
                    .map(|i| (i as f64, 1.0 / (1.0 + i as f64)))
                    .collect(),
            },
            Series {
                name: "nan is skipped".into(),
                points: vec![(0.0, f64::NAN), (1.0, 0.5)],
            },
        ];
        write_loss_plot(&path, "vq", &series).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W as u32, H as u32));
        let blue = buf.chunks(3).filter(|p| p == &COLORS[0]).count();
        assert!(blue > 200, "curve pixels: {blue}");
        assert_eq!(tick_label(0.001), "0.001");
        assert_eq!(tick_label(1e-5), "1e-5");
    }
}
