// Records shared with src/gpu/layout.rs, member for member (a test there reflects this
// file with naga and compares every size and offset with the Rust structs). Part of
// every kernel's prelude (src/gpu/prelude.rs), after the catalogue constants.

// Term.j of a first-order sum P_i.
const NO_FEATURE: u32 = 0xffffffffu;
// Workgroup size of the one-dimensional kernels; side of the per-pixel kernel's.
const WG_1D: u32 = 64u;
const WG_2D: u32 = 16u;

// Sum k of an integral corner: P_i (j = NO_FEATURE) or Q_ij, union feature indices.
struct Term {
    i: u32,
    j: u32,
}

// The info buffer: sizes of the call, each union feature's catalogue code, the sums.
struct Info {
    d: u32,
    s: u32,
    regions: u32,
    windows: u32,
    codes: array<u32, MAX_FEATURES>,
    terms: array<Term>,
}

// A region the sums are built over; bases are word offsets into the shared buffers
// (input: (w+2)(h+2) bordered pixels; features: d planes of w*h; sums: s planes of
// (w+1)(h+1) i64).
struct Region {
    w: u32,
    h: u32,
    in_base: u32,
    feat_base: u32,
    integ_base: u32,
    pad: array<u32, 3>,
}

// A batch: a sub-descriptor (union index of each feature) over one region, t_sub
// outputs per window from out_base; its own region lies at (ox, oy) in the region.
struct Batch {
    region: u32,
    d_sub: u32,
    t_sub: u32,
    out_base: u32,
    idx: array<u32, MAX_FEATURES>,
    ox: u32,
    oy: u32,
    pad: array<u32, 2>,
}

// A candidate window (in the region the sums are built over), its batch and its index
// inside the batch.
struct Window {
    x: u32,
    y: u32,
    w: u32,
    h: u32,
    batch: u32,
    local: u32,
    pad: array<u32, 2>,
}
