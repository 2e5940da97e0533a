//! Policy videos: rendered frames, optionally over a strip that plots a per-step reward along
//! the episode with a cursor at the frame's step, encoded as an animated GIF (the `gif`
//! crate) or an H.264 MP4 (through `ffmpeg`, when it is on PATH).

use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};

use anyhow::anyhow;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::curves::colour;
use super::font::{ensure_font, font};

/// Height of the reward strip under each frame, in pixels.
pub const STRIP_H: usize = 72;

/// The per-step values a strip draws, with their name in its label.
pub struct Strip<'a> {
    pub label: String,
    pub values: &'a [f64],
}

impl Strip<'_> {
    fn range(&self) -> (f64, f64) {
        let (lo, hi) = self
            .values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if !(lo.is_finite() && hi.is_finite()) {
            return (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.1).max(1e-3);
        (lo - pad, hi + pad)
    }
}

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the reward strip failed: {e:?}")
}

/// `frame` `(h, w, 3)` with `strip` drawn under it for step `step` (0-based index into its
/// values): `(h + STRIP_H, w, 3)`.
pub fn compose(
    frame: &[u8],
    w: usize,
    h: usize,
    strip: &Strip,
    step: usize,
) -> anyhow::Result<Vec<u8>> {
    let mut out = vec![255u8; w * (h + STRIP_H) * 3];
    out[..frame.len()].copy_from_slice(frame);
    ensure_font()?;
    {
        let root = BitMapBackend::with_buffer(&mut out, (w as u32, (h + STRIP_H) as u32))
            .into_drawing_area();
        let (_, area) = root.split_vertically(h as u32);
        let n = strip.values.len().max(2);
        let (lo, hi) = strip.range();
        let mut chart = ChartBuilder::on(&area)
            .margin_left(6)
            .margin_right(8)
            .margin_top(18)
            .margin_bottom(4)
            .y_label_area_size(38)
            .build_cartesian_2d(0f64..(n - 1) as f64, lo..hi)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_labels(3)
            .label_style(font(9.0))
            .y_label_formatter(&|y| format!("{y:.2}"))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(draw_err)?;
        let all: Vec<(f64, f64)> = strip
            .values
            .iter()
            .enumerate()
            .map(|(i, &v)| (i as f64, v))
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(
                all.clone(),
                RGBColor(200, 200, 200).stroke_width(1),
            )))
            .map_err(draw_err)?;
        let upto = &all[..(step + 1).min(all.len())];
        chart
            .draw_series(std::iter::once(PathElement::new(
                upto.to_vec(),
                colour(0).stroke_width(2),
            )))
            .map_err(draw_err)?;
        if let Some(&(x, v)) = upto.last() {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, lo), (x, hi)],
                    colour(3).stroke_width(1),
                )))
                .map_err(draw_err)?;
            let style = TextStyle::from(font(11.0))
                .pos(Pos::new(HPos::Left, VPos::Center))
                .color(&BLACK);
            area.draw(&Text::new(
                format!("{}  step {}: {v:+.3}", strip.label, step + 1),
                (8, 9),
                style,
            ))
            .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(out)
}

/// Writes frames one at a time to a GIF or an MP4 (chosen by the file's extension).
pub enum VideoWriter {
    Gif(gif::Encoder<std::io::BufWriter<std::fs::File>>, u16),
    Mp4(Child),
}

impl VideoWriter {
    /// Refuses a file name that is neither `.gif` nor `.mp4` (before any work is done).
    pub fn check_format(path: &Path) -> anyhow::Result<()> {
        match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
            "gif" | "mp4" => Ok(()),
            other => anyhow::bail!(
                "{}: unknown video format `{other}`; write a .gif or an .mp4",
                path.display()
            ),
        }
    }

    /// A writer of `(h, w, 3)` frames at `fps` to `path` (`.gif` or `.mp4`).
    pub fn create(path: &Path, w: usize, h: usize, fps: f64) -> anyhow::Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext {
            "gif" => {
                let file = std::fs::File::create(path)
                    .map_err(|e| anyhow!("cannot create {}: {e}", path.display()))?;
                let mut enc =
                    gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])?;
                enc.set_repeat(gif::Repeat::Infinite)?;
                // GIF delays are in hundredths of a second
                let delay = (100.0 / fps).round().max(2.0) as u16;
                Ok(Self::Gif(enc, delay))
            }
            "mp4" => {
                anyhow::ensure!(
                    w.is_multiple_of(2) && h.is_multiple_of(2),
                    "an MP4 (H.264, yuv420p) needs an even width and height, not {w}×{h}"
                );
                let child = Command::new("ffmpeg")
                    .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
                    .args(["-s", &format!("{w}x{h}"), "-r", &format!("{fps}"), "-i", "-"])
                    .args(["-pix_fmt", "yuv420p", "-c:v", "libx264"])
                    .arg(path)
                    .stdin(Stdio::piped())
                    .spawn()
                    .map_err(|e| {
                        anyhow!("an .mp4 is encoded by ffmpeg, which did not start ({e}); install it (Debian: apt-get install ffmpeg) or write a .gif")
                    })?;
                Ok(Self::Mp4(child))
            }
            other => anyhow::bail!(
                "{}: unknown video format `{other}`; write a .gif or an .mp4",
                path.display()
            ),
        }
    }

    pub fn push(&mut self, rgb: &[u8], w: usize, h: usize) -> anyhow::Result<()> {
        match self {
            Self::Gif(enc, delay) => {
                let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, rgb, 10);
                frame.delay = *delay;
                enc.write_frame(&frame)?;
            }
            Self::Mp4(child) => child
                .stdin
                .as_mut()
                .expect("piped")
                .write_all(rgb)
                .map_err(|e| anyhow!("ffmpeg stopped taking frames: {e}"))?,
        }
        Ok(())
    }

    pub fn finish(self) -> anyhow::Result<()> {
        match self {
            Self::Gif(enc, _) => {
                enc.into_inner()?.flush()?;
            }
            Self::Mp4(mut child) => {
                drop(child.stdin.take());
                let status = child.wait()?;
                anyhow::ensure!(status.success(), "ffmpeg failed ({status})");
            }
        }
        Ok(())
    }
}
