//! Sequences: OTB-layout folders (`img/NNNN.jpg|png` + `groundtruth_rect.txt`), plain
//! folders of frames, and video files decoded by the system's `ffmpeg`. Ground-truth
//! parsing (comma, tab or space separated; all-zero or NaN lines = unlabelled), sparse
//! annotation by linear interpolation, and a decode-ahead frame reader on its own
//! thread (frames are streamed, never all held in memory).
//!
//! RGB-D sequences: a folder with `rgb/NNNN.jpg|png`, `depth/NNNN.png` (16-bit grey, one
//! per colour frame with the same number, `depth_scale` metres per unit, 0 = hole) and
//! `calib.json` (read by [`SensorCalib::load`], the one definition), and optionally
//! `groundtruth_rect.txt`. Its frames carry their depth plane ([`Frame::depth`]);
//! everything that reads a sequence reads it the same way.

use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::{DepthPlane, Frame};
use crate::rgbd::SensorCalib;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Instant;

const IMAGE_EXT: [&str; 5] = ["jpg", "jpeg", "png", "bmp", "ppm"];
const VIDEO_EXT: [&str; 6] = ["mp4", "avi", "mkv", "mov", "webm", "mpg"];

/// Where the frames of a sequence come from.
#[derive(Clone, Debug)]
pub enum FrameSource {
    Images(Vec<PathBuf>),
    /// An RGB-D folder: colour and depth frames pairwise, and the sensor's calibration.
    Rgbd {
        rgb: Vec<PathBuf>,
        depth: Vec<PathBuf>,
        calib: Arc<SensorCalib>,
    },
    /// `frames`: the count ffprobe reports for the whole file (the container's, else
    /// the packets it could read); the reader fails when fewer decode. `start` and
    /// `count` (from [`Sequence::truncate`]) select the frames handed out.
    Video {
        path: PathBuf,
        width: u32,
        height: u32,
        frames: Option<usize>,
        start: usize,
        count: Option<usize>,
    },
}

/// A tracking sequence: its frames and, when present, per-frame ground truth.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub name: String,
    pub path: PathBuf,
    pub source: FrameSource,
    /// One entry per frame; `None` = unlabelled.
    pub ground_truth: Option<Vec<Option<BBox>>>,
    pub gt_path: Option<PathBuf>,
}

impl Sequence {
    /// Opens an OTB folder, a plain folder of frames, or a video file.
    pub fn open(path: &Path) -> Result<Sequence> {
        if !path.exists() {
            return Err(Error::sequence(path, "no such file or folder"));
        }
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "sequence".into());
        if path.is_file() {
            let ext = ext_of(path);
            if VIDEO_EXT.contains(&ext.as_str()) {
                let (width, height, frames) = probe_video(path)?;
                return Ok(Sequence {
                    name,
                    path: path.to_path_buf(),
                    source: FrameSource::Video {
                        path: path.to_path_buf(),
                        width,
                        height,
                        frames,
                        start: 0,
                        count: None,
                    },
                    ground_truth: None,
                    gt_path: None,
                });
            }
            return Err(Error::sequence(path, format!("not a sequence folder nor a video file (.{ext})")));
        }
        let (img_dir, source) = if path.join("rgb").is_dir() || path.join("depth").is_dir() {
            let dir = path.join("rgb");
            (dir, open_rgbd(path)?)
        } else {
            let img_dir = if path.join("img").is_dir() { path.join("img") } else { path.to_path_buf() };
            let frames = list_frames(&img_dir)?;
            (img_dir, FrameSource::Images(frames))
        };
        let mut seq = Sequence { name, path: path.to_path_buf(), source, ground_truth: None, gt_path: None };
        let gt = path.join("groundtruth_rect.txt");
        if gt.is_file() {
            let boxes = parse_ground_truth(&gt)?;
            let n = seq.len().unwrap();
            if boxes.len() != n {
                return Err(Error::ground_truth(
                    &gt,
                    None,
                    format!("{} ground-truth lines for {} frames in {}", boxes.len(), n, img_dir.display()),
                ));
            }
            seq.ground_truth = Some(boxes);
            seq.gt_path = Some(gt);
        }
        Ok(seq)
    }

    /// Attaches ground truth from a file (must have one line per frame when the frame
    /// count is known).
    pub fn with_ground_truth(mut self, gt: &Path) -> Result<Sequence> {
        let boxes = parse_ground_truth(gt)?;
        if let Some(n) = self.len() {
            if boxes.len() != n {
                return Err(Error::ground_truth(
                    gt,
                    None,
                    format!("{} ground-truth lines for {} frames", boxes.len(), n),
                ));
            }
        }
        self.ground_truth = Some(boxes);
        self.gt_path = Some(gt.to_path_buf());
        Ok(self)
    }

    /// Number of frames, when known without decoding.
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> Option<usize> {
        match &self.source {
            FrameSource::Images(v) => Some(v.len()),
            FrameSource::Rgbd { rgb, .. } => Some(rgb.len()),
            FrameSource::Video { frames, start, count, .. } => {
                frames.map(|n| n.saturating_sub(*start)).map(|n| count.map_or(n, |c| c.min(n)))
            }
        }
    }

    /// First labelled box of the ground truth (for frame 0 it must be labelled).
    pub fn initial_box(&self) -> Option<BBox> {
        self.ground_truth.as_ref().and_then(|g| g.first().copied().flatten())
    }

    /// Keeps only frames `start..start+count` (of the frames kept so far).
    pub fn truncate(&mut self, start: usize, count: Option<usize>) {
        match &mut self.source {
            FrameSource::Images(v) => {
                let end = count.map(|c| (start + c).min(v.len())).unwrap_or(v.len());
                *v = v[start.min(v.len())..end].to_vec();
            }
            FrameSource::Rgbd { rgb, depth, .. } => {
                for v in [rgb, depth] {
                    let end = count.map(|c| (start + c).min(v.len())).unwrap_or(v.len());
                    *v = v[start.min(v.len())..end].to_vec();
                }
            }
            FrameSource::Video { start: s0, count: c0, .. } => {
                *s0 += start;
                *c0 = match (*c0, count) {
                    (Some(a), Some(b)) => Some(a.saturating_sub(start).min(b)),
                    (Some(a), None) => Some(a.saturating_sub(start)),
                    (None, b) => b,
                };
            }
        }
        if let Some(g) = &mut self.ground_truth {
            let end = count.map(|c| (start + c).min(g.len())).unwrap_or(g.len());
            *g = g[start.min(g.len())..end].to_vec();
        }
    }

    /// A reader that decodes frames ahead on another thread.
    pub fn reader(&self) -> Result<FrameReader> {
        FrameReader::start(self.source.clone(), 8)
    }

    /// A reader that decodes `block` frames at a time (image folders: on every core),
    /// then hands them out; nothing decodes while they are consumed, so a timed
    /// consumer has the cores to itself (benchmarks), and memory holds one block.
    /// Videos are read from the decoding thread, `block` frames at a time.
    pub fn block_reader(&self, block: usize) -> Result<BlockReader> {
        let block = block.max(1);
        let inner = match &self.source {
            FrameSource::Images(v) => BlockSource::Images { frames: Frames::Colour(v.clone()), next: 0 },
            FrameSource::Rgbd { rgb, depth, calib } => {
                BlockSource::Images { frames: Frames::Rgbd(rgb.clone(), depth.clone(), calib.clone()), next: 0 }
            }
            FrameSource::Video { .. } => BlockSource::Reader(self.reader()?),
        };
        Ok(BlockReader { inner, block, buf: std::collections::VecDeque::new(), stopped: false })
    }

    /// Decodes frame `i` directly (images only; for videos use the reader).
    pub fn frame(&self, i: usize) -> Result<Frame> {
        match &self.source {
            FrameSource::Images(v) => {
                let p = v
                    .get(i)
                    .ok_or_else(|| Error::input(format!("frame {} out of range ({} frames)", i + 1, v.len())))?;
                load_image(p)
            }
            FrameSource::Rgbd { rgb, depth, calib } => {
                let p = rgb
                    .get(i)
                    .ok_or_else(|| Error::input(format!("frame {} out of range ({} frames)", i + 1, rgb.len())))?;
                load_rgbd(p, &depth[i], calib)
            }
            FrameSource::Video { .. } => {
                let mut r = self.reader()?;
                for _ in 0..i {
                    r.next().ok_or_else(|| Error::input(format!("frame {} out of range", i + 1)))??;
                }
                Ok(r.next().ok_or_else(|| Error::input(format!("frame {} out of range", i + 1)))??.frame)
            }
        }
    }
}

/// Whether the sequence's frames carry depth (an RGB-D folder).
impl Sequence {
    pub fn has_depth(&self) -> bool {
        matches!(self.source, FrameSource::Rgbd { .. })
    }
}

/// The frames of an RGB-D folder (see the module header): `rgb/` and `depth/` numbered
/// alike, one depth frame per colour frame, and a valid `calib.json`.
fn open_rgbd(path: &Path) -> Result<FrameSource> {
    let (rgb_dir, depth_dir, calib_path) = (path.join("rgb"), path.join("depth"), path.join("calib.json"));
    for dir in [&rgb_dir, &depth_dir] {
        if !dir.is_dir() {
            return Err(Error::sequence(dir, "RGB-D sequence without this folder (needs rgb/, depth/ and calib.json)"));
        }
    }
    if !calib_path.is_file() {
        return Err(Error::sequence(&calib_path, "RGB-D sequence without its calib.json"));
    }
    let calib = Arc::new(SensorCalib::load(&calib_path)?);
    let rgb = list_frames(&rgb_dir)?;
    let depth = list_frames(&depth_dir)?;
    let num = |p: &Path| p.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u64>().ok());
    for (i, c) in rgb.iter().enumerate() {
        let want = num(c);
        match depth.get(i) {
            Some(d) if num(d) == want && want.is_some() => {}
            _ => {
                let stem = c.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                return Err(Error::sequence(
                    depth_dir.join(format!("{stem}.png")),
                    format!(
                        "no depth frame for colour frame {} ({} colour, {} depth frames)",
                        c.display(),
                        rgb.len(),
                        depth.len()
                    ),
                ));
            }
        }
    }
    if depth.len() != rgb.len() {
        return Err(Error::sequence(
            &depth[rgb.len()],
            format!("depth frame without a colour frame ({} colour, {} depth frames)", rgb.len(), depth.len()),
        ));
    }
    Ok(FrameSource::Rgbd { rgb, depth, calib })
}

/// Reads a 16-bit greyscale depth PNG, naming the file on failure.
pub fn load_depth(p: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let bytes = std::fs::read(p).map_err(|e| Error::io(p, e))?;
    let img =
        image::load_from_memory(&bytes).map_err(|e| Error::sequence(p, format!("cannot decode depth frame: {e}")))?;
    match img {
        image::DynamicImage::ImageLuma16(g) => {
            let (w, h) = g.dimensions();
            Ok((w, h, g.into_raw()))
        }
        other => {
            Err(Error::sequence(p, format!("depth frame is not a 16-bit greyscale image (it is {:?})", other.color())))
        }
    }
}

/// Decodes one RGB-D frame: colour, then its depth, which must be of the colour frame's
/// size (and of the calibration's); errors name the file at fault.
pub fn load_rgbd(rgb: &Path, depth: &Path, calib: &Arc<SensorCalib>) -> Result<Frame> {
    let frame = load_image(rgb)?;
    let (w, h, raw) = load_depth(depth)?;
    if (w, h) != (frame.width, frame.height) {
        return Err(Error::sequence(
            depth,
            format!("depth frame is {w}x{h}, its colour frame {} is {}x{}", rgb.display(), frame.width, frame.height),
        ));
    }
    let k = &calib.intrinsics;
    if (k.width, k.height) != (w, h) {
        return Err(Error::sequence(
            depth,
            format!("depth frame is {w}x{h}, calib.json says {}x{}", k.width, k.height),
        ));
    }
    Ok(frame.with_depth(DepthPlane::new(w, h, raw, calib.clone())))
}

fn ext_of(p: &Path) -> String {
    p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

/// Lists the image frames of a folder in order; numbered names (`0001.jpg`) must have
/// no gap, so a missing frame is reported by number rather than silently skipped.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && IMAGE_EXT.contains(&ext_of(p).as_str()))
        .collect();
    if v.is_empty() {
        return Err(Error::sequence(dir, "no image frames (jpg, png, bmp, ppm) found"));
    }
    let num = |p: &PathBuf| p.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u64>().ok());
    if v.iter().all(|p| num(p).is_some()) {
        v.sort_by_key(|p| num(p).unwrap());
        for w in v.windows(2) {
            let (a, b) = (num(&w[0]).unwrap(), num(&w[1]).unwrap());
            if b != a + 1 {
                return Err(Error::sequence(
                    dir,
                    format!("frame {} missing (after {})", a + 1, w[0].file_name().unwrap().to_string_lossy()),
                ));
            }
        }
    } else {
        v.sort();
    }
    Ok(v)
}

/// Decodes an image file to RGB8, naming the file on failure. A JPEG must end its last
/// scan with the end-of-image marker: the decoder fills a truncated file's missing rows
/// with grey and reports success, so a cut-off frame would otherwise be tracked (and
/// scored) as if it were whole.
pub fn load_image(p: &Path) -> Result<Frame> {
    let bytes = std::fs::read(p).map_err(|e| Error::io(p, e))?;
    let format = image::guess_format(&bytes)
        .or_else(|_| image::ImageFormat::from_path(p))
        .map_err(|e| Error::sequence(p, format!("cannot decode frame: {e}")))?;
    if format == image::ImageFormat::Jpeg && !jpeg_complete(&bytes) {
        return Err(Error::sequence(
            p,
            format!("truncated JPEG: no end-of-image marker after the last scan ({} bytes)", bytes.len()),
        ));
    }
    let img = image::load_from_memory_with_format(&bytes, format)
        .map_err(|e| Error::sequence(p, format!("cannot decode frame: {e}")))?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    Ok(Frame::new(w, h, rgb.into_raw()))
}

/// Whether a JPEG's end-of-image marker (FF D9) follows its last start-of-scan marker
/// (FF DA). Neither pair can occur inside entropy-coded data (an FF there is followed by
/// 00 or a restart marker), so a file cut anywhere in its last scan fails, while an EOI
/// of an embedded thumbnail (before the main scan) does not count and bytes after the
/// final EOI are allowed.
pub fn jpeg_complete(bytes: &[u8]) -> bool {
    let last = |m: u8| bytes.windows(2).rposition(|w| w[0] == 0xFF && w[1] == m);
    match (last(0xDA), last(0xD9)) {
        (Some(sos), Some(eoi)) => eoi > sos,
        _ => false,
    }
}

/// Parses an OTB ground-truth file: `x,y,w,h` per line, separated by commas, tabs or
/// spaces. All-zero or NaN lines are unlabelled (`None`).
pub fn parse_ground_truth(p: &Path) -> Result<Vec<Option<BBox>>> {
    let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
    parse_ground_truth_str(&text, p)
}

pub fn parse_ground_truth_str(text: &str, p: &Path) -> Result<Vec<Option<BBox>>> {
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let last_nonempty = lines.iter().rposition(|l| !l.trim().is_empty()).map(|i| i + 1).unwrap_or(0);
    for (ln, line) in lines[..last_nonempty].iter().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            return Err(Error::ground_truth(p, Some(ln + 1), "empty line"));
        }
        let vals: Vec<&str> = t.split([',', '\t', ' ', ';']).filter(|s| !s.is_empty()).collect();
        if vals.len() != 4 {
            return Err(Error::ground_truth(
                p,
                Some(ln + 1),
                format!("expected 4 values x,y,w,h, found {} in '{t}'", vals.len()),
            ));
        }
        let mut v = [0.0; 4];
        for (k, s) in vals.iter().enumerate() {
            v[k] = s
                .parse::<f64>()
                .map_err(|_| Error::ground_truth(p, Some(ln + 1), format!("unparsable value '{s}'")))?;
        }
        out.push(ground_truth_label(v).map_err(|e| Error::ground_truth(p, Some(ln + 1), format!("{e} in '{t}'")))?);
    }
    Ok(out)
}

/// One ground-truth row `x,y,w,h` as a label: `None` (unlabelled) for a row with a NaN or
/// all zeros, an error for an infinite value or a non-positive size. The rule of
/// [`parse_ground_truth`], for ground truth that does not come from a file (the Python
/// bindings' `metrics`).
pub fn ground_truth_label(v: [f64; 4]) -> std::result::Result<Option<BBox>, String> {
    if v.iter().any(|x| x.is_nan()) || v.iter().all(|&x| x == 0.0) {
        return Ok(None);
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err("non-finite value".into());
    }
    if v[2] <= 0.0 || v[3] <= 0.0 {
        return Err(format!("box with non-positive size {}x{}", v[2], v[3]));
    }
    Ok(Some(BBox::new(v[0], v[1], v[2], v[3])))
}

/// Writes boxes one `x,y,w,h` line per frame (unlabelled frames as `0,0,0,0`).
pub fn write_boxes(p: &Path, boxes: &[Option<BBox>]) -> Result<()> {
    let mut s = String::new();
    for b in boxes {
        match b {
            Some(b) => s.push_str(&b.format()),
            None => s.push_str("0,0,0,0"),
        }
        s.push('\n');
    }
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
}

/// Sparse annotation: fills unlabelled frames between labelled ones by linear
/// interpolation of x, y, w, h. Frames before the first or after the last label are
/// held at the nearest label.
pub fn interpolate(sparse: &[Option<BBox>]) -> Result<Vec<BBox>> {
    let labelled: Vec<usize> = sparse.iter().enumerate().filter(|(_, b)| b.is_some()).map(|(i, _)| i).collect();
    if labelled.is_empty() {
        return Err(Error::input("no labelled frame to interpolate from"));
    }
    let mut out = Vec::with_capacity(sparse.len());
    for i in 0..sparse.len() {
        let k = labelled.partition_point(|&l| l <= i);
        let b = if k == 0 {
            sparse[labelled[0]].unwrap()
        } else if k == labelled.len() {
            sparse[labelled[k - 1]].unwrap()
        } else {
            let (i0, i1) = (labelled[k - 1], labelled[k]);
            let (a, b) = (sparse[i0].unwrap(), sparse[i1].unwrap());
            let t = (i - i0) as f64 / (i1 - i0) as f64;
            BBox::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), a.w + t * (b.w - a.w), a.h + t * (b.h - a.h))
        };
        out.push(b);
    }
    Ok(out)
}

fn ffmpeg_missing(path: &Path, what: &str, e: std::io::Error) -> Error {
    Error::sequence(path, format!("decoding video needs the '{what}' executable on PATH ({e}); install ffmpeg (e.g. apt-get install ffmpeg) or extract the frames to a folder"),
    )
}

fn probe_video(path: &Path) -> Result<(u32, u32, Option<usize>)> {
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-count_packets",
            "-show_entries",
            "stream=width,height,nb_frames,nb_read_packets",
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .output()
        .map_err(|e| ffmpeg_missing(path, "ffprobe", e))?;
    if !out.status.success() {
        return Err(Error::sequence(path, format!("ffprobe failed: {}", String::from_utf8_lossy(&out.stderr).trim())));
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let vals: Vec<&str> = s.trim().split(',').collect();
    let parse = |i: usize| vals.get(i).and_then(|v| v.trim().parse::<u64>().ok());
    // the container's count when it has one: the packets ffprobe could read stop where
    // a truncated file does, so they cannot tell it is truncated
    let frames = parse(2).filter(|&n| n > 0).or(parse(3)).map(|n| n as usize);
    match (parse(0), parse(1)) {
        (Some(w), Some(h)) if w > 0 && h > 0 => Ok((w as u32, h as u32, frames)),
        _ => Err(Error::sequence(path, format!("ffprobe found no video stream (said '{}')", s.trim()))),
    }
}

/// One decoded frame with its index and decode time.
#[derive(Clone, Debug)]
pub struct DecodedFrame {
    pub index: usize,
    pub frame: Frame,
    pub decode_seconds: f64,
}

/// Decodes frames on a background thread, `ahead` frames ahead of the consumer.
pub struct FrameReader {
    rx: crossbeam_channel::Receiver<Result<DecodedFrame>>,
    _handle: std::thread::JoinHandle<()>,
}

impl FrameReader {
    pub fn start(source: FrameSource, ahead: usize) -> Result<FrameReader> {
        let (tx, rx) = crossbeam_channel::bounded(ahead);
        let handle = match source {
            FrameSource::Images(_) | FrameSource::Rgbd { .. } => std::thread::spawn(move || {
                let frames = Frames::of(source);
                for i in 0..frames.len() {
                    let t = Instant::now();
                    let r = frames.load(i).map(|frame| DecodedFrame {
                        index: i,
                        frame,
                        decode_seconds: t.elapsed().as_secs_f64(),
                    });
                    let stop = r.is_err();
                    if tx.send(r).is_err() || stop {
                        return;
                    }
                }
            }),
            FrameSource::Video { path, width, height, frames, start, count } => {
                let mut child = Command::new("ffmpeg")
                    .args(["-v", "error", "-i"])
                    .arg(&path)
                    .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .map_err(|e| ffmpeg_missing(&path, "ffmpeg", e))?;
                let mut stdout = child.stdout.take().unwrap();
                // drained on its own thread, so a chatty decoder cannot block on a full pipe
                let mut stderr = child.stderr.take().unwrap();
                let errors = std::thread::spawn(move || {
                    let mut s = String::new();
                    let _ = stderr.read_to_string(&mut s);
                    s
                });
                std::thread::spawn(move || {
                    let n = width as usize * height as usize * 3;
                    let end = count.map(|c| start + c);
                    let stop = |mut child: std::process::Child| {
                        let _ = child.kill();
                        let _ = child.wait();
                    };
                    // i: frames decoded so far in the file
                    let mut i = 0;
                    loop {
                        if end.is_some_and(|e| i >= e) {
                            stop(child);
                            return;
                        }
                        let t = Instant::now();
                        let mut buf = vec![0u8; n];
                        let mut got = 0;
                        while got < n {
                            match stdout.read(&mut buf[got..]) {
                                Ok(0) => break,
                                Ok(k) => got += k,
                                Err(e) => {
                                    let _ = tx.send(Err(Error::io(&path, e)));
                                    stop(child);
                                    return;
                                }
                            }
                        }
                        if got == 0 {
                            let status = child.wait();
                            let err = errors.join().unwrap_or_default();
                            let err = err.trim();
                            let said = if err.is_empty() { String::new() } else { format!(": {err}") };
                            let failed = match status {
                                Ok(s) if !s.success() => Some(format!("ffmpeg failed at frame {} ({s}){said}", i + 1)),
                                Err(e) => Some(format!("ffmpeg at frame {}: {e}", i + 1)),
                                // a decoder that stops early on a damaged file may still exit 0
                                _ => frames.filter(|&f| i < f).map(|f| {
                                    let what = "truncated or damaged video";
                                    format!("{what}: {i} of the {f} frames ffprobe counts decoded{said}")
                                }),
                            };
                            if let Some(m) = failed {
                                let _ = tx.send(Err(Error::sequence(&path, m)));
                            }
                            return;
                        }
                        if got < n {
                            let _ = tx.send(Err(Error::sequence(
                                &path,
                                format!("truncated frame {} ({got} of {n} bytes)", i + 1),
                            )));
                            stop(child);
                            return;
                        }
                        if i >= start {
                            let frame = Frame::new(width, height, buf);
                            let index = i - start;
                            let decoded = DecodedFrame { index, frame, decode_seconds: t.elapsed().as_secs_f64() };
                            if tx.send(Ok(decoded)).is_err() {
                                stop(child);
                                return;
                            }
                        }
                        i += 1;
                    }
                })
            }
        };
        Ok(FrameReader { rx, _handle: handle })
    }
}

/// Image frames to decode one by one: colour, or colour and depth.
enum Frames {
    Colour(Vec<PathBuf>),
    Rgbd(Vec<PathBuf>, Vec<PathBuf>, Arc<SensorCalib>),
}

impl Frames {
    fn of(source: FrameSource) -> Frames {
        match source {
            FrameSource::Rgbd { rgb, depth, calib } => Frames::Rgbd(rgb, depth, calib),
            FrameSource::Images(v) => Frames::Colour(v),
            FrameSource::Video { .. } => Frames::Colour(Vec::new()),
        }
    }
    fn len(&self) -> usize {
        match self {
            Frames::Colour(v) | Frames::Rgbd(v, ..) => v.len(),
        }
    }
    fn load(&self, i: usize) -> Result<Frame> {
        match self {
            Frames::Colour(v) => load_image(&v[i]),
            Frames::Rgbd(c, d, k) => load_rgbd(&c[i], &d[i], k),
        }
    }
}

enum BlockSource {
    Images { frames: Frames, next: usize },
    Reader(FrameReader),
}

/// See [`Sequence::block_reader`]. Stops after the first frame that fails (its error
/// is the last item), as [`FrameReader`] does.
pub struct BlockReader {
    inner: BlockSource,
    block: usize,
    buf: std::collections::VecDeque<Result<DecodedFrame>>,
    stopped: bool,
}

impl BlockReader {
    fn fill(&mut self) {
        let items: Vec<Result<DecodedFrame>> = match &mut self.inner {
            BlockSource::Images { frames, next } => {
                use rayon::prelude::*;
                let start = *next;
                let end = (start + self.block).min(frames.len());
                *next = end;
                (start..end)
                    .into_par_iter()
                    .map(|i| {
                        let t = Instant::now();
                        frames.load(i).map(|frame| DecodedFrame {
                            index: i,
                            frame,
                            decode_seconds: t.elapsed().as_secs_f64(),
                        })
                    })
                    .collect()
            }
            BlockSource::Reader(r) => r.by_ref().take(self.block).collect(),
        };
        for r in items {
            let stop = r.is_err();
            self.buf.push_back(r);
            if stop {
                self.stopped = true;
                break;
            }
        }
        if self.buf.is_empty() {
            self.stopped = true;
        }
    }
}

impl Iterator for BlockReader {
    type Item = Result<DecodedFrame>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.buf.is_empty() && !self.stopped {
            self.fill();
        }
        self.buf.pop_front()
    }
}

impl Iterator for FrameReader {
    type Item = Result<DecodedFrame>;
    fn next(&mut self) -> Option<Self::Item> {
        self.rx.recv().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_truth_separators_and_unlabelled() {
        let p = Path::new("gt.txt");
        let g = parse_ground_truth_str("1,2,3,4\n5\t6\t7\t8\n9 10 11 12\n0,0,0,0\nNaN,NaN,NaN,NaN\n1.5,2.5,3,4\n", p)
            .unwrap();
        assert_eq!(g.len(), 6);
        assert_eq!(g[1], Some(BBox::new(5.0, 6.0, 7.0, 8.0)));
        assert_eq!(g[2], Some(BBox::new(9.0, 10.0, 11.0, 12.0)));
        assert!(g[3].is_none() && g[4].is_none());
        let e = parse_ground_truth_str("1,2,3,4\n1,2,x,4\n", p).unwrap_err().to_string();
        assert!(e.contains("gt.txt:2") && e.contains("'x'"), "{e}");
        let e = parse_ground_truth_str("1,2,3\n", p).unwrap_err().to_string();
        assert!(e.contains("gt.txt:1") && e.contains("expected 4"), "{e}");
        let e = parse_ground_truth_str("1,2,0,4\n", p).unwrap_err().to_string();
        assert!(e.contains("non-positive"), "{e}");
    }

    #[test]
    fn interpolation_is_linear() {
        let a = BBox::new(10.0, 20.0, 30.0, 40.0);
        let b = BBox::new(20.0, 30.0, 40.0, 60.0);
        let s = vec![Some(a), None, None, None, Some(b), None];
        let f = interpolate(&s).unwrap();
        assert_eq!(f[0], a);
        assert_eq!(f[2], BBox::new(15.0, 25.0, 35.0, 50.0));
        assert_eq!(f[4], b);
        assert_eq!(f[5], b);
    }
}
