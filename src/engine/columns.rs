//! Whole-frame feature images by plane ([`PlanarStack`]) and the copy of a tracker's
//! own features out of shared images, one row at a time ([`ColumnCopy`]): how the
//! population pass's trackers build their integral tensors from one frame's images
//! without a copy of their region's features.

use crate::features::{Feature, FeatureSet, FeatureStack};
use crate::geometry::IRect;
use crate::integral::{PlaneCol, PlaneRows};

/// Whole-frame feature images stored plane by plane (`d` planes of `w x h` values, in
/// the set's catalogue order), so a tracker's row reads its own features' values only
/// (pixel-interleaved images make every row read all of the union's values).
pub(crate) struct PlanarStack {
    pub(super) set: FeatureSet,
    pub(super) region: IRect,
    pub(super) planes: Vec<f64>,
}

impl PlanarStack {
    /// The planes of `st`'s images (the same values).
    pub(super) fn from_stack(st: &FeatureStack) -> PlanarStack {
        let (n, d) = (st.region.area() as usize, st.d);
        let mut planes = vec![0.0; n * d];
        for (k, plane) in planes.chunks_exact_mut(n.max(1)).enumerate() {
            for (o, px) in plane.iter_mut().zip(st.data.chunks_exact(d)) {
                *o = px[k];
            }
        }
        PlanarStack { set: st.set, region: st.region, planes }
    }

    /// Feature `k`'s plane.
    #[inline]
    pub(super) fn plane(&self, k: usize) -> &[f64] {
        let n = self.region.area() as usize;
        &self.planes[k * n..(k + 1) * n]
    }
}

/// Where [`ColumnCopy`] reads: pixel-interleaved images, or planes.
#[derive(Clone, Copy)]
pub(super) enum Images<'a> {
    Pixels(&'a FeatureStack),
    Planes(&'a PlanarStack),
}

impl Images<'_> {
    fn set(&self) -> FeatureSet {
        match self {
            Images::Pixels(s) => s.set,
            Images::Planes(s) => s.set,
        }
    }

    fn region(&self) -> IRect {
        match self {
            Images::Pixels(s) => s.region,
            Images::Planes(s) => s.region,
        }
    }
}

/// Copies the features `set` over `region` out of `src` (images over `region` or over
/// a larger one, for a superset of `set`, or of it less X and Y) one row at a time: a
/// feature `src` has is copied, X and Y it lacks are written as
/// `compute_features_from(.., region, y0, ..)` writes them.
pub(super) struct ColumnCopy<'a> {
    pub(super) read: Read<'a>,
    region: IRect,
    y0: i32,
    srcs: Vec<Src>,
    /// the source column of each copied feature (0 for X and Y)
    idx: Vec<usize>,
}

/// How [`ColumnCopy`] reads: rows of pixel images, or the region's features in planes,
/// read in place.
pub(super) enum Read<'a> {
    Pixels(&'a FeatureStack),
    Planes(PlaneRows<'a>),
}

enum Src {
    Col(usize),
    X,
    Y,
}

impl<'a> ColumnCopy<'a> {
    pub(super) fn new(src: Images<'a>, region: IRect, y0: i32, set: FeatureSet) -> ColumnCopy<'a> {
        let cols = src.set().features();
        let srcs: Vec<Src> = set
            .features()
            .into_iter()
            .map(|f| match cols.iter().position(|c| *c == f) {
                Some(i) => Src::Col(i),
                None if f == Feature::X => Src::X,
                None if f == Feature::Y => Src::Y,
                None => panic!("feature {f:?} is not in the shared images"),
            })
            .collect();
        debug_assert!(src.region().contains_rect(&region));
        let idx = srcs.iter().map(|s| if let Src::Col(i) = *s { i } else { 0 }).collect();
        let read = match src {
            Images::Planes(st) => {
                let sw = st.region.w as usize;
                let (ox, oy) = ((region.x - st.region.x) as usize, (region.y - st.region.y) as usize);
                let cols = srcs
                    .iter()
                    .map(|s| match *s {
                        Src::Col(i) => PlaneCol::Plane(st.plane(i)),
                        Src::X => PlaneCol::X,
                        Src::Y => PlaneCol::Y,
                    })
                    .collect();
                Read::Planes(PlaneRows { cols, start: oy * sw + ox, stride: sw, y_base: region.y - y0 })
            }
            Images::Pixels(st) => Read::Pixels(st),
        };
        ColumnCopy { read, region, y0, srcs, idx }
    }

    /// Row `y` of the region (`w x d` values) into `o`.
    #[inline]
    pub(super) fn row(&self, y: usize, o: &mut [f64]) {
        let (w, d) = (self.region.w as usize, self.srcs.len());
        let o = &mut o[..w * d];
        let st = match &self.read {
            Read::Pixels(st) => st,
            Read::Planes(pr) => return pr.row(y, o),
        };
        let sr = st.region;
        let sw = sr.w as usize;
        let (ox, oy) = ((self.region.x - sr.x) as usize, (self.region.y - sr.y) as usize);
        let yv = (y as i32 + self.region.y - self.y0) as f64;
        // the copied columns pixel by pixel (X and Y first take column 0, then are
        // written over)
        let dw = st.d;
        let row = &st.data[((oy + y) * sw + ox) * dw..][..w * dw];
        crate::dispatch_d!(d, gather_pixels(&self.idx, row, dw, o));
        for (k, s) in self.srcs.iter().enumerate() {
            let col = o[k..].iter_mut().step_by(d);
            match *s {
                Src::Col(_) => {}
                Src::X => col.enumerate().for_each(|(x, o)| *o = x as f64),
                Src::Y => col.for_each(|o| *o = yv),
            }
        }
    }
}

/// `o`'s pixels (`D` values each) from `row`'s (`dw` each): value `k` is the row's
/// value `idx[k]`.
#[inline(always)]
fn gather_pixels<const D: usize>(idx: &[usize], row: &[f64], dw: usize, o: &mut [f64]) {
    let idx: [usize; D] = std::array::from_fn(|k| idx[k].min(dw - 1));
    for (o, s) in o.chunks_exact_mut(D).zip(row.chunks_exact(dw)) {
        let o: &mut [f64; D] = o.try_into().unwrap();
        for k in 0..D {
            // SAFETY: idx[k] < dw = s.len() (clamped above)
            o[k] = unsafe { *s.get_unchecked(idx[k]) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::compute_features_from;
    use crate::image::Frame;

    #[test]
    fn rows_from_planes_equal_rows_from_pixel_images() {
        // a frame with distinct values everywhere, its images of the union less X, Y
        let (w, h) = (23u32, 17u32);
        let rgb = (0..w * h * 3).map(|i| ((i * 37 + i / 5) % 251) as u8).collect();
        let frame = Frame::new(w, h, rgb);
        let union = FeatureSet::parse("R,B,Ix,Iy,Iyy,Mag,Dir").unwrap();
        let mut st = FeatureStack { set: union, region: frame.bounds(), d: 0, data: Vec::new() };
        compute_features_from(&frame, frame.bounds(), 0, union, &mut st);
        let planes = PlanarStack::from_stack(&st);
        assert_eq!(planes.planes.len(), st.data.len());
        let region = IRect::new(4, 3, 11, 9);
        for names in ["R,B,Iyy", "X,Y,Dir", "R,X,Iy,Mag,Y", "B"] {
            let set = FeatureSet::parse(names).unwrap();
            let d = set.len();
            // the reference: the region's own images (X, Y counted from row 3)
            let mut own = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_from(&frame, region, region.y, set, &mut own);
            let (a, b) = (
                ColumnCopy::new(Images::Pixels(&st), region, region.y, set),
                ColumnCopy::new(Images::Planes(&planes), region, region.y, set),
            );
            let (mut ra, mut rb) = (vec![f64::NAN; region.w as usize * d], vec![f64::NAN; region.w as usize * d]);
            for y in 0..region.h as usize {
                a.row(y, &mut ra);
                b.row(y, &mut rb);
                let want = &own.data[y * region.w as usize * d..][..region.w as usize * d];
                assert_eq!(ra, want, "{names}, row {y}, pixel images");
                assert_eq!(rb, want, "{names}, row {y}, planes");
            }
        }
    }
}
