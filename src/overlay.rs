//! Overlays: frames written as PNG with the tracked box (green) and, when known, the
//! ground-truth box (magenta: told apart from green by colour-blind eyes too), a legend
//! naming the two and the frame number. Text is drawn with the small built-in bitmap font
//! here ([`draw_text`], upper case, digits and a little punctuation), so no font file is
//! needed and the pixels are the same on every machine; the preset planner's panels
//! (camera/presets.rs) are labelled with it too.

use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use std::path::Path;

/// The tracked box's colour.
pub const TRACKER_COLOUR: [u8; 3] = [40, 255, 40];
/// The ground-truth box's colour.
pub const GT_COLOUR: [u8; 3] = [255, 0, 255];

/// 5x7 glyphs: seven rows of five pixels each ('#' set), for the characters of `GLYPHS`.
const FONT: [(char, [&str; 7]); 44] = [
    ('0', [" ### ", "#   #", "#  ##", "# # #", "##  #", "#   #", " ### "]),
    ('1', ["  #  ", " ##  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### "]),
    ('2', [" ### ", "#   #", "    #", "   # ", "  #  ", " #   ", "#####"]),
    ('3', ["#####", "   # ", "  #  ", "   # ", "    #", "#   #", " ### "]),
    ('4', ["   # ", "  ## ", " # # ", "#  # ", "#####", "   # ", "   # "]),
    ('5', ["#####", "#    ", "#### ", "    #", "    #", "#   #", " ### "]),
    ('6', ["  ## ", " #   ", "#    ", "#### ", "#   #", "#   #", " ### "]),
    ('7', ["#####", "    #", "   # ", "  #  ", " #   ", " #   ", " #   "]),
    ('8', [" ### ", "#   #", "#   #", " ### ", "#   #", "#   #", " ### "]),
    ('9', [" ### ", "#   #", "#   #", " ####", "    #", "   # ", " ##  "]),
    ('A', [" ### ", "#   #", "#   #", "#####", "#   #", "#   #", "#   #"]),
    ('B', ["#### ", "#   #", "#   #", "#### ", "#   #", "#   #", "#### "]),
    ('C', [" ### ", "#   #", "#    ", "#    ", "#    ", "#   #", " ### "]),
    ('D', ["###  ", "#  # ", "#   #", "#   #", "#   #", "#  # ", "###  "]),
    ('E', ["#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#####"]),
    ('F', ["#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#    "]),
    ('G', [" ### ", "#   #", "#    ", "# ###", "#   #", "#   #", " ####"]),
    ('H', ["#   #", "#   #", "#   #", "#####", "#   #", "#   #", "#   #"]),
    ('I', [" ### ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### "]),
    ('J', ["  ###", "   # ", "   # ", "   # ", "   # ", "#  # ", " ##  "]),
    ('K', ["#   #", "#  # ", "# #  ", "##   ", "# #  ", "#  # ", "#   #"]),
    ('L', ["#    ", "#    ", "#    ", "#    ", "#    ", "#    ", "#####"]),
    ('M', ["#   #", "## ##", "# # #", "# # #", "#   #", "#   #", "#   #"]),
    ('N', ["#   #", "#   #", "##  #", "# # #", "#  ##", "#   #", "#   #"]),
    ('O', [" ### ", "#   #", "#   #", "#   #", "#   #", "#   #", " ### "]),
    ('P', ["#### ", "#   #", "#   #", "#### ", "#    ", "#    ", "#    "]),
    ('Q', [" ### ", "#   #", "#   #", "#   #", "# # #", "#  # ", " ## #"]),
    ('R', ["#### ", "#   #", "#   #", "#### ", "# #  ", "#  # ", "#   #"]),
    ('S', [" ####", "#    ", "#    ", " ### ", "    #", "    #", "#### "]),
    ('T', ["#####", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  "]),
    ('U', ["#   #", "#   #", "#   #", "#   #", "#   #", "#   #", " ### "]),
    ('V', ["#   #", "#   #", "#   #", "#   #", "#   #", " # # ", "  #  "]),
    ('W', ["#   #", "#   #", "#   #", "# # #", "# # #", "# # #", " # # "]),
    ('X', ["#   #", "#   #", " # # ", "  #  ", " # # ", "#   #", "#   #"]),
    ('Y', ["#   #", "#   #", " # # ", "  #  ", "  #  ", "  #  ", "  #  "]),
    ('Z', ["#####", "    #", "   # ", "  #  ", " #   ", "#    ", "#####"]),
    (':', ["     ", "  #  ", "  #  ", "     ", "  #  ", "  #  ", "     "]),
    ('.', ["     ", "     ", "     ", "     ", "     ", " ##  ", " ##  "]),
    ('-', ["     ", "     ", "     ", "#####", "     ", "     ", "     "]),
    ('/', ["    #", "    #", "   # ", "  #  ", " #   ", "#    ", "#    "]),
    ('=', ["     ", "     ", "#####", "     ", "#####", "     ", "     "]),
    ('+', ["     ", "  #  ", "  #  ", "#####", "  #  ", "  #  ", "     "]),
    (',', ["     ", "     ", "     ", "     ", " ##  ", "  #  ", " #   "]),
    ('%', ["##   ", "##  #", "   # ", "  #  ", " #   ", "#  ##", "   ##"]),
];

/// Width and height in pixels of `text` drawn at `scale` (6 x 8 per character: a glyph
/// and a column / row of space).
pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
    (text.chars().count() as u32 * 6 * scale, 8 * scale)
}

fn put(img: &mut image::RgbImage, x: i32, y: i32, colour: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(colour));
    }
}

/// Fills the `w` x `h` rectangle at (`x`, `y`) (clipped to the image).
pub fn fill_rect(img: &mut image::RgbImage, x: i32, y: i32, w: u32, h: u32, colour: [u8; 3]) {
    for yy in y..y + h as i32 {
        for xx in x..x + w as i32 {
            put(img, xx, yy, colour);
        }
    }
}

/// Draws `text` (upper-cased; characters without a glyph as blanks) with its top-left
/// corner at (`x`, `y`), each font pixel a `scale` x `scale` square.
pub fn draw_text(img: &mut image::RgbImage, x: i32, y: i32, text: &str, scale: u32, colour: [u8; 3]) {
    let s = scale.max(1) as i32;
    for (k, c) in text.chars().flat_map(char::to_uppercase).enumerate() {
        let Some((_, rows)) = FONT.iter().find(|(g, _)| *g == c) else { continue };
        for (r, row) in rows.iter().enumerate() {
            for (col, px) in row.chars().enumerate() {
                if px == '#' {
                    let (gx, gy) = (x + (k as i32 * 6 + col as i32) * s, y + r as i32 * s);
                    fill_rect(img, gx, gy, s as u32, s as u32, colour);
                }
            }
        }
    }
}

/// Draws the outline of `b` (OTB convention) `thickness` pixels wide, growing outwards.
pub fn draw_rect(img: &mut image::RgbImage, b: &BBox, colour: [u8; 3], thickness: i32) {
    let r = b.to_irect();
    for t in 0..thickness {
        for x in r.x - t..r.x + r.w + t {
            put(img, x, r.y - t, colour);
            put(img, x, r.y + r.h - 1 + t, colour);
        }
        for y in r.y - t..r.y + r.h + t {
            put(img, r.x - t, y, colour);
            put(img, r.x + r.w - 1 + t, y, colour);
        }
    }
}

/// The text scale for a frame `width` pixels wide: 1 up to 480 px, then one more per 480.
pub fn text_scale(width: u32) -> u32 {
    1 + width / 480
}

/// Draws the boxes (ground truth first, the tracked box over it) and, in the top-left
/// corner on a dark panel, the frame number (`index + 1`) and a legend of the colours.
pub fn draw_overlay(img: &mut image::RgbImage, index: usize, tracked: &BBox, gt: Option<&BBox>) {
    let s = text_scale(img.width());
    if let Some(g) = gt {
        draw_rect(img, g, GT_COLOUR, s as i32);
    }
    draw_rect(img, tracked, TRACKER_COLOUR, 2 * s as i32);
    let mut lines: Vec<(String, Option<[u8; 3]>)> = vec![(format!("FRAME {}", index + 1), None)];
    lines.push(("TRACKER".into(), Some(TRACKER_COLOUR)));
    if gt.is_some() {
        lines.push(("GROUND TRUTH".into(), Some(GT_COLOUR)));
    }
    let pad = 3 * s;
    let swatch = 10 * s;
    let w = lines.iter().map(|(t, _)| text_size(t, s).0 + swatch + pad).max().unwrap_or(0) + 2 * pad;
    let line_h = 10 * s;
    let h = lines.len() as u32 * line_h + pad;
    fill_rect(img, 0, 0, w, h, [0, 0, 0]);
    for (i, (t, c)) in lines.iter().enumerate() {
        let y = (pad + i as u32 * line_h) as i32;
        let mut x = pad as i32;
        if let Some(c) = c {
            fill_rect(img, x, y + 2 * s as i32, swatch - 3 * s, 3 * s, *c);
            x += swatch as i32;
        }
        draw_text(img, x, y, t, s, c.unwrap_or([255, 255, 255]));
    }
}

/// Writes `frame` to `dir/NNNN.png` with the boxes, frame number and legend drawn
/// ([`draw_overlay`]).
pub fn write_overlay(dir: &Path, index: usize, frame: &Frame, tracked: &BBox, gt: Option<&BBox>) -> Result<()> {
    let p = dir.join(format!("{:04}.png", index + 1));
    let mut img = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone())
        .ok_or_else(|| Error::file(&p, None, "frame buffer has the wrong size"))?;
    draw_overlay(&mut img, index, tracked, gt);
    img.save(&p).map_err(|e| Error::file(&p, None, format!("cannot write overlay: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(w: u32, h: u32) -> image::RgbImage {
        image::RgbImage::from_pixel(w, h, image::Rgb([90, 90, 90]))
    }

    #[test]
    fn boxes_in_their_colours_at_their_edges() {
        let mut img = grey(320, 240);
        // OTB boxes are 1-based: (101, 81) is pixel (100, 80)
        let tracked = BBox::new(101.0, 81.0, 60.0, 40.0);
        let gt = BBox::new(181.0, 141.0, 50.0, 30.0);
        draw_overlay(&mut img, 6, &tracked, Some(&gt));
        let at = |x, y| img.get_pixel(x, y).0;
        // tracked: edges at x = 100 and 159, y = 80 and 119, two pixels wide outwards
        for (x, y) in [(100, 90), (99, 90), (159, 100), (160, 100), (130, 80), (130, 79), (130, 119), (130, 120)] {
            assert_eq!(at(x, y), TRACKER_COLOUR, "({x}, {y})");
        }
        // inside and outside the tracked box: untouched
        assert_eq!(at(130, 100), [90, 90, 90]);
        assert_eq!(at(97, 90), [90, 90, 90]);
        // ground truth: one pixel wide at x = 180 and 229, y = 140 and 169
        for (x, y) in [(180, 150), (229, 150), (200, 140), (200, 169)] {
            assert_eq!(at(x, y), GT_COLOUR, "({x}, {y})");
        }
        assert_eq!(at(179, 150), [90, 90, 90]);
        // the legend: a dark panel in the corner with white text (the frame number) and the
        // two colour swatches
        let panel: Vec<[u8; 3]> = (0..60).flat_map(|y| (0..90).map(move |x| (x, y))).map(|(x, y)| at(x, y)).collect();
        assert!(panel.contains(&[255, 255, 255]));
        assert!(panel.contains(&TRACKER_COLOUR) && panel.contains(&GT_COLOUR));
        assert!(panel.contains(&[0, 0, 0]));
    }

    #[test]
    fn frame_number_is_drawn_and_differs_by_frame() {
        let draw = |i| {
            let mut img = grey(200, 100);
            draw_overlay(&mut img, i, &BBox::new(100.0, 50.0, 20.0, 20.0), None);
            img
        };
        let (a, b) = (draw(0), draw(41));
        assert_ne!(a, b, "frames 1 and 42 draw the same label");
        // without ground truth: no magenta anywhere
        assert!(!a.pixels().any(|p| p.0 == GT_COLOUR));
    }

    #[test]
    fn text_glyphs() {
        let mut img = grey(40, 10);
        draw_text(&mut img, 0, 0, "1", 1, [255, 0, 0]);
        // '1': the top row's middle pixel set, its corners not
        assert_eq!(img.get_pixel(2, 0).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(0, 0).0, [90, 90, 90]);
        // the bottom row ' ### '
        assert_eq!(img.get_pixel(1, 6).0, [255, 0, 0]);
        assert_eq!(text_size("ZOOM 2X", 2), (84, 16));
        // every glyph has seven rows of five
        assert!(FONT.iter().all(|(_, r)| r.iter().all(|row| row.len() == 5)));
    }
}
