//! The study's sequences decoded into memory ([`LoadedSeq`]), with their ground truth,
//! initial box and what population passes keep of each frame between passes.

use crate::engine::prep::PrepStore;
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use crate::sequence::Sequence;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A sequence decoded into memory with its ground truth and initial box.
pub struct LoadedSeq {
    pub name: String,
    pub path: PathBuf,
    /// shared handles, so a population pass's trackers can lend a frame to its
    /// coordinator thread
    pub frames: Vec<Arc<Frame>>,
    pub gt: Vec<Option<BBox>>,
    pub init: BBox,
    /// what population passes keep of each frame between passes (see [`crate::engine::prep::FramePrep`])
    pub prep: PrepStore,
}

/// Opens and decodes a sequence (first `frames` frames when given); it must have
/// ground truth with a labelled first frame.
pub fn load_sequence(path: &Path, frames: Option<usize>) -> Result<LoadedSeq> {
    let mut seq = Sequence::open(path)?;
    if frames.is_some() {
        seq.truncate(0, frames);
    }
    let gt = seq.ground_truth.clone().ok_or_else(|| {
        Error::ground_truth(path, None, "the optimiser needs ground truth (groundtruth_rect.txt) to score descriptors")
    })?;
    let init =
        seq.initial_box().ok_or_else(|| Error::ground_truth(path, None, "the first frame has no ground-truth box"))?;
    let mut out = Vec::new();
    // decoded on every core, a block at a time (the study holds them all anyway)
    for f in seq.block_reader(64)? {
        out.push(Arc::new(f?.frame));
    }
    if out.len() < 2 {
        return Err(Error::sequence(path, format!("{} frame(s): need at least 2 to track", out.len())));
    }
    let n = out.len().min(gt.len());
    out.truncate(n);
    Ok(LoadedSeq {
        name: seq.name.clone(),
        path: path.to_path_buf(),
        prep: PrepStore::new(out.len()),
        frames: out,
        gt: gt[..n].to_vec(),
        init,
    })
}
