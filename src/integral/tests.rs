//! Tests of the integral tensor: every build and row source against each other and against
//! directly computed covariances.

use super::full::{build_fixed, build_fused, PAR_VALUES};
use crate::covariance::SymMat;
use crate::features::{FeatureSet, FeatureStack};
use crate::geometry::IRect;

use super::rows::{fused_row, row_kernel, Flat, PlaneCol, PlaneRows};
use super::split::build_fused_split;
use super::tensor::{upper_index, IntegralTensor, SplitTensor, SubIndex};

#[test]
fn a_region_cut_in_two_gives_every_windows_sums() {
    use crate::features::{compute_features_from, compute_features_into};
    use crate::image::Frame;
    let (fw, fh) = (48u32, 40u32);
    let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
    let f = Frame::new(fw, fh, rgb);
    let region = IRect::new(5, 4, 30, 31);
    for (set, exact) in [(FeatureSet::parse("R,G,B,X,Y").unwrap(), true), (FeatureSet::all(), false)] {
        let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_into(&f, region, set, &mut st);
        let whole = IntegralTensor::build(&st);
        let cut = 17;
        let (ra, rb) = (IRect::new(5, 4, 30, cut - 4), IRect::new(5, cut, 30, 35 - cut));
        compute_features_from(&f, ra, region.y, set, &mut st);
        let top = IntegralTensor::build(&st);
        compute_features_from(&f, rb, region.y, set, &mut st);
        let bottom = IntegralTensor::build(&st);
        let split = SplitTensor { top: &top, bottom: &bottom };
        let sub = SubIndex::new(FeatureSet::parse("G,X,Y").unwrap(), set);
        let k = whole.stride;
        for w in [
            IRect::new(6, 5, 9, 20),
            IRect::new(10, 16, 12, 2),
            IRect::new(5, 4, 30, 31),
            IRect::new(7, 5, 4, 3),
            IRect::new(9, 20, 5, 9),
        ] {
            let (mut a, mut b) = (vec![0.0; k], vec![0.0; k]);
            whole.window_sums(&w.relative_to(&region), None, &mut a);
            split.window_sums(&w, None, &mut b);
            for (x, y) in a.iter().zip(&b) {
                // colour and position are integers: their sums are exact either way
                if exact {
                    assert_eq!(x, y, "{set} {w:?}");
                } else {
                    assert!((x - y).abs() <= 1e-11 * x.abs().max(1.0), "{set} {w:?}: {x} vs {y}");
                }
            }
            let n = sub.d + sub.q.len();
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            whole.window_sums(&w.relative_to(&region), Some(&sub), &mut a);
            split.window_sums(&w, Some(&sub), &mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-11 * x.abs().max(1.0)), "{set} {w:?} sub");
        }
    }
}

#[test]
fn lattice_build_gives_the_full_builds_corners_bit_for_bit() {
    use crate::features::compute_features_into;
    use crate::image::Frame;
    let (fw, fh) = (90u32, 70u32);
    let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
    let f = Frame::new(fw, fh, rgb);
    for (set, region) in [
        (FeatureSet::all(), IRect::new(3, 2, 81, 64)),
        (FeatureSet::parse("R,Ix,Mag").unwrap(), IRect::new(0, 0, 90, 70)),
        (FeatureSet::parse("G,X,Y,Dir").unwrap(), IRect::new(10, 5, 7, 40)),
    ] {
        let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_into(&f, region, set, &mut st);
        let full = IntegralTensor::build(&st);
        let (w, h) = (region.w as usize, region.h as usize);
        // a grid of windows' corners, with and without the border, and a lone column
        for (cols, rows) in [
            ((0..=w).step_by(5).chain([w]).collect::<Vec<_>>(), (0..=h).step_by(3).collect::<Vec<_>>()),
            ((2..w).step_by(7).collect(), (1..h).step_by(4).chain([h]).collect()),
            (vec![w / 2], vec![h]),
        ] {
            let (mut cols, mut rows) = (cols, rows);
            cols.dedup();
            rows.dedup();
            let mut lat = IntegralTensor::default();
            lat.rebuild_lattice(&st, &cols, &rows);
            // and on two threads (the helper takes the columns right of the middle)
            let mut lat2 = IntegralTensor::default();
            lat2.rebuild_lattice_with(&st, &cols, &rows, true);
            for &y in &rows {
                for &x in &cols {
                    for l in [&lat, &lat2] {
                        let (a, b) = (full.corner(x, y), l.corner(x, y));
                        assert!(a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits()), "{set} corner ({x}, {y})");
                    }
                }
            }
            // windows on the lattice: the same covariances and means as from the full build
            let win = IRect::new(
                cols[0] as i32,
                rows[0] as i32,
                (cols[cols.len() - 1] - cols[0]) as i32,
                (rows[rows.len() - 1] - rows[0]) as i32,
            );
            if win.area() > 0 {
                let t = set.len() * (set.len() + 1) / 2;
                let (mut a, mut b, mut ma, mut mb) =
                    (vec![0.0; t], vec![0.0; t], vec![0.0; set.len()], vec![0.0; set.len()]);
                full.window_moments(&win, None, &mut a, Some(&mut ma));
                lat.window_moments(&win, None, &mut b, Some(&mut mb));
                assert_eq!((a, ma), (b, mb), "{set} {win:?}");
            }
        }
        // built from rows handed over one at a time: the same values
        let row = |y: usize, r: &mut [f64]| r.copy_from_slice(&st.data[y * w * set.len()..(y + 1) * w * set.len()]);
        let mut byrows = IntegralTensor::default();
        byrows.rebuild_rows(region, set, &mut { row }, None);
        assert!(
            full.data[..(w + 1) * (h + 1) * full.stride]
                .iter()
                .zip(&byrows.data)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{set} rows"
        );
        let (cols, rows) = ((0..=w).step_by(4).collect::<Vec<_>>(), (0..=h).step_by(5).collect::<Vec<_>>());
        byrows.rebuild_rows(region, set, &mut { row }, Some((&cols, &rows)));
        for &y in &rows {
            for &x in &cols {
                assert!(
                    full.corner(x, y).iter().zip(byrows.corner(x, y)).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{set} rows lattice ({x}, {y})"
                );
            }
        }
        // the tensor goes back to full builds
        let mut t = IntegralTensor::default();
        // an empty lattice holds nothing (and builds nothing)
        t.rebuild_lattice(&st, &[], &[]);
        t.rebuild_lattice(&st, &[0, 1], &[0, 1]);
        t.rebuild(&st);
        assert!(full.data[..(w + 1) * (h + 1) * full.stride]
            .iter()
            .zip(&t.data)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(t.corner(w, h), full.corner(w, h));
    }
}

#[test]
fn planes_read_in_place_give_the_stacks_build_bit_for_bit() {
    use crate::features::{compute_features_from, Feature};
    use crate::image::Frame;
    let (fw, fh) = (400u32, 300u32);
    let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
    let f = Frame::new(fw, fh, rgb);
    // whole-frame images of every feature but X and Y, one plane each
    let union = FeatureSet::parse("R,G,B,Ix,Iy,Ixx,Iyy,Mag,Dir").unwrap();
    let mut st = FeatureStack { set: union, region: f.bounds(), d: 0, data: Vec::new() };
    compute_features_from(&f, f.bounds(), 0, union, &mut st);
    let planes: Vec<Vec<f64>> = (0..st.d).map(|k| st.data.iter().skip(k).step_by(st.d).copied().collect()).collect();
    let all = FeatureSet::all();
    // (set, region, the frame row Y counts from); the last is above PAR_VALUES
    for (set, region, y0) in [
        (FeatureSet::parse("R,X,Iy,Y,Dir").unwrap(), IRect::new(7, 5, 60, 45), 5),
        (FeatureSet::parse("G,Ixx").unwrap(), IRect::new(31, 0, 17, 300), 0),
        (FeatureSet::parse("X,Y,Mag").unwrap(), IRect::new(100, 50, 33, 70), 20),
        (all, IRect::new(0, 10, 400, 290), 4),
    ] {
        let d = set.len();
        assert_eq!(set == all, region.area() as usize * (d + d * (d + 1) / 2) >= PAR_VALUES);
        let mut own = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_from(&f, region, y0, set, &mut own);
        let want = IntegralTensor::build(&own);
        let cols = set
            .features()
            .into_iter()
            .map(|ft| match ft {
                Feature::X => PlaneCol::X,
                Feature::Y => PlaneCol::Y,
                _ => PlaneCol::Plane(&planes[union.features().iter().position(|u| *u == ft).unwrap()]),
            })
            .collect();
        let src = PlaneRows {
            cols,
            start: (region.y * fw as i32 + region.x) as usize,
            stride: fw as usize,
            y_base: region.y - y0,
        };
        let mut got = IntegralTensor::default();
        got.rebuild_planes(region, set, &src, None);
        let len = (region.w as usize + 1) * (region.h as usize + 1) * want.stride;
        assert!(
            want.data[..len].iter().zip(&got.data[..len]).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{set} {region:?}"
        );
        let (w, h) = (region.w as usize, region.h as usize);
        let (lc, lr) = ((1..=w).step_by(6).collect::<Vec<_>>(), (0..=h).step_by(4).chain([h]).collect::<Vec<_>>());
        let mut lr = lr;
        lr.dedup();
        got.rebuild_planes(region, set, &src, Some((&lc, &lr)));
        for &y in &lr {
            for &x in &lc {
                assert!(
                    want.corner(x, y).iter().zip(got.corner(x, y)).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{set} {region:?} lattice ({x}, {y})"
                );
            }
        }
        // the interleaved rows the planes give are the region's own images
        let mut row = vec![f64::NAN; w * d];
        for y in [0, h / 2, h - 1] {
            src.row(y, &mut row);
            assert_eq!(row, own.data[y * w * d..(y + 1) * w * d], "{set} {region:?} row {y}");
        }
    }
}

#[test]
#[should_panic]
fn a_corner_off_the_lattice_is_not_read() {
    use crate::features::compute_features_into;
    use crate::image::Frame;
    let f = Frame::new(20, 20, vec![7; 20 * 20 * 3]);
    let region = IRect::new(0, 0, 20, 20);
    let set = FeatureSet::parse("R,G").unwrap();
    let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
    compute_features_into(&f, region, set, &mut st);
    let mut lat = IntegralTensor::default();
    lat.rebuild_lattice(&st, &[0, 10], &[0, 10]);
    let mut out = vec![0.0; 5];
    lat.window_sums(&IRect::new(0, 0, 5, 10), None, &mut out);
}

#[test]
fn two_thread_build_gives_the_one_thread_values() {
    use crate::features::compute_features_into;
    use crate::image::Frame;
    let (fw, fh) = (90u32, 70u32);
    let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
    let f = Frame::new(fw, fh, rgb);
    for (set, region) in [
        (FeatureSet::all(), IRect::new(3, 2, 81, 64)),
        (FeatureSet::parse("R,Ix,Mag").unwrap(), IRect::new(0, 0, 90, 70)),
        (FeatureSet::all(), IRect::new(10, 5, 3, 40)),
    ] {
        let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_into(&f, region, set, &mut st);
        let one = IntegralTensor::build(&st);
        let (w, h) = (region.w as usize, region.h as usize);
        let mut two = vec![0.0; one.data.len()];
        crate::dispatch_d!(set.len(), build_split_for_test(&st.data, w, h, &mut two));
        // every corner block, bit for bit (the border of zeros included)
        assert!(one.data.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "{set} {region:?}");
        // through the engine's entry point too (a region above the threshold)
        let mut t = IntegralTensor::default();
        t.rebuild_with(&st, true);
        assert!(one.data.iter().zip(&t.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    fn build_split_for_test<const D: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
        dispatch_ds!(D, build_fused_split(feat, w, h, data))
    }
}

#[test]
fn fused_and_two_pass_builds_agree() {
    // the parallel two-pass build only runs on very large regions: compare it with
    // the fused one directly on a small one (same values, entry by entry)
    let (w, h) = (13usize, 9usize);
    let feat: Vec<f64> = (0..w * h * 4).map(|i| ((i * 7919) % 251) as f64 * 0.37 - 20.0).collect();
    let s = 4 + 10;
    let mut a = vec![0.0; (w + 1) * (h + 1) * s];
    let mut b = a.clone();
    build_fused::<4, 14>(&mut Flat { feat: &feat, n: w * 4 }, w, h, &mut a);
    build_fixed::<4>(&feat, w, h, &mut b);
    assert_eq!(a, b);
    assert!(a.iter().any(|v| *v != 0.0));
}

#[test]
fn the_avx2_row_kernel_gives_the_baseline_bits() {
    fn check<const D: usize, const S: usize>() {
        let w = 29;
        let feat: Vec<f64> =
            (0..w * D).map(|i| ((i * 7919) % 251) as f64 * 0.37 - 20.0 + 1.0 / (i + 3) as f64).collect();
        let up: Vec<f64> = (0..w * S).map(|i| (i as f64).sqrt() * 1e3 + 0.1).collect();
        let (mut acc_a, mut acc_b) = ([0.5f64; S], [0.5f64; S]);
        let (mut a, mut b) = (vec![0.0; w * S], vec![0.0; w * S]);
        fused_row::<D, S>(&mut acc_a, &feat, &mut a, &up);
        row_kernel::<D, S>()(&mut acc_b, &feat, &mut b, &up);
        assert_eq!(a, b, "D = {D}");
        assert_eq!(acc_a, acc_b, "D = {D}");
    }
    // the small-block path (products first) and the large one (straight in)
    check::<4, 14>();
    check::<11, 77>();
    check::<16, 152>();
}
use crate::covariance::covariance_direct;
use crate::features::compute_features;
use crate::image::Frame;

fn noise_frame(w: u32, h: u32, seed: u64) -> Frame {
    let mut s = seed;
    let mut rgb = Vec::new();
    for _ in 0..w * h * 3 {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        rgb.push((s >> 56) as u8);
    }
    Frame::new(w, h, rgb)
}

#[test]
fn upper_index_is_dense() {
    let d = 5;
    let mut k = 0;
    for i in 0..d {
        for j in i..d {
            assert_eq!(upper_index(i, j, d), k);
            k += 1;
        }
    }
}

#[test]
fn window_covariance_matches_direct() {
    let f = noise_frame(40, 30, 7);
    let region = IRect::new(3, 2, 30, 25);
    let st = compute_features(&f, region, FeatureSet::all());
    let it = IntegralTensor::build(&st);
    for r in [IRect::new(0, 0, 30, 25), IRect::new(5, 4, 8, 8), IRect::new(10, 3, 3, 9)] {
        let mut c = SymMat::zeros(11);
        it.covariance(&r, &mut c);
        let samples: Vec<&[f64]> = (r.y..r.y + r.h)
            .flat_map(|y| (r.x..r.x + r.w).map(move |x| (x as usize, y as usize)))
            .map(|(x, y)| st.pixel(x, y))
            .collect();
        let mut direct = covariance_direct(&samples);
        direct.regularise();
        assert!(c.rel_frobenius(&direct) < 1e-10, "window {r:?}: {}", c.rel_frobenius(&direct));
        // sub-descriptor = principal sub-matrix
        let sub = FeatureSet::parse("G,Y,Ixx,Dir").unwrap();
        let si = SubIndex::new(sub, FeatureSet::all());
        let mut cs = SymMat::zeros(4);
        it.covariance_sub(&r, &si, &mut cs);
        let mut full = SymMat::zeros(11);
        it.covariance(&r, &mut full);
        let pr = full.principal(&sub.indices_in(FeatureSet::all()));
        assert!(cs.rel_frobenius(&pr) < 1e-14);
    }
}
