//! Overlays: frames written as PNG with the tracked box (green) and, when known, the
//! ground-truth box (red) drawn on them.

use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use std::path::Path;

fn draw_rect(img: &mut image::RgbImage, b: &BBox, colour: [u8; 3], thickness: i32) {
    let r = b.to_irect();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let mut put = |x: i32, y: i32| {
        if x >= 0 && y >= 0 && x < w && y < h {
            img.put_pixel(x as u32, y as u32, image::Rgb(colour));
        }
    };
    for t in 0..thickness {
        for x in r.x - t..r.x + r.w + t {
            put(x, r.y - t);
            put(x, r.y + r.h - 1 + t);
        }
        for y in r.y - t..r.y + r.h + t {
            put(r.x - t, y);
            put(r.x + r.w - 1 + t, y);
        }
    }
}

/// Writes `frame` to `dir/NNNN.png` with the boxes drawn.
pub fn write_overlay(dir: &Path, index: usize, frame: &Frame, tracked: &BBox, gt: Option<&BBox>) -> Result<()> {
    let mut img = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone()).expect("frame buffer size");
    if let Some(g) = gt {
        draw_rect(&mut img, g, [255, 40, 40], 1);
    }
    draw_rect(&mut img, tracked, [40, 255, 40], 2);
    let p = dir.join(format!("{:04}.png", index + 1));
    img.save(&p).map_err(|e| Error::file(&p, None, format!("cannot write overlay: {e}")))
}
