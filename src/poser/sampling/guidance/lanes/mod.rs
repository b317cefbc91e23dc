//! The reverse pass of [`Guidance`] over eight frames at once, one frame per SIMD lane: the
//! operations of the per-frame pass (`Guidance::frame`) in the same order, so the same numbers
//! bit for bit, on an AVX2 register (intrinsics: left to the auto-vectoriser, arrays of eight
//! ran no faster than the per-frame pass) or, on the portable path, on arrays of eight (SSE or
//! NEON code). The frames of a window share the joints, bones and sites, so the lanes never
//! diverge: masks become zero weights and branches become per-lane selects.

use super::{Guidance, NORM_FLOOR};
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, ROOT_SENSOR, SENSOR_JOINTS};
use crate::body::skeleton::{NUM_JOINTS, PARENTS};
use crate::poser::model::config::MOTION_DIM;
use crate::poser::model::kernels::Isa;
use glam::{Mat3, Vec3};
use simd::{Lanes, Simd};

mod simd;

/// Frames per call.
pub(super) const LANES: usize = 8;

/// Eight 3-vectors, one per lane.
#[derive(Clone, Copy)]
struct V<S> {
    x: S,
    y: S,
    z: S,
}

impl<S: Simd> V<S> {
    #[inline(always)]
    fn zero() -> Self {
        V::splat(Vec3::ZERO)
    }
    #[inline(always)]
    fn splat(v: Vec3) -> Self {
        V {
            x: S::splat(v.x),
            y: S::splat(v.y),
            z: S::splat(v.z),
        }
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        V {
            x: self.x.add(o.x),
            y: self.y.add(o.y),
            z: self.z.add(o.z),
        }
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        V {
            x: self.x.sub(o.x),
            y: self.y.sub(o.y),
            z: self.z.sub(o.z),
        }
    }
    /// Each lane's vector times that lane's scalar.
    #[inline(always)]
    fn scale(self, s: S) -> Self {
        V {
            x: self.x.mul(s),
            y: self.y.mul(s),
            z: self.z.mul(s),
        }
    }
    #[inline(always)]
    fn div(self, s: S) -> Self {
        V {
            x: self.x.div(s),
            y: self.y.div(s),
            z: self.z.div(s),
        }
    }
    #[inline(always)]
    fn dot(self, o: Self) -> S {
        self.x.mul(o.x).add(self.y.mul(o.y)).add(self.z.mul(o.z))
    }
    #[inline(always)]
    fn cross(self, o: Self) -> Self {
        V {
            x: self.y.mul(o.z).sub(o.y.mul(self.z)),
            y: self.z.mul(o.x).sub(o.z.mul(self.x)),
            z: self.x.mul(o.y).sub(o.x.mul(self.y)),
        }
    }
    #[inline(always)]
    fn select(pick: S::Mask, a: Self, b: Self) -> Self {
        V {
            x: S::select(pick, a.x, b.x),
            y: S::select(pick, a.y, b.y),
            z: S::select(pick, a.z, b.z),
        }
    }
}

/// Eight 3×3 matrices by columns, one per lane.
#[derive(Clone, Copy)]
struct M<S>([V<S>; 3]);

impl<S: Simd> M<S> {
    #[inline(always)]
    fn splat(m: Mat3) -> Self {
        M([V::splat(m.x_axis), V::splat(m.y_axis), V::splat(m.z_axis)])
    }
    #[inline(always)]
    fn apply(self, v: V<S>) -> V<S> {
        let [a, b, c] = self.0;
        a.scale(v.x).add(b.scale(v.y)).add(c.scale(v.z))
    }
    #[inline(always)]
    fn mat(self, o: Self) -> Self {
        M([self.apply(o.0[0]), self.apply(o.0[1]), self.apply(o.0[2])])
    }
    #[inline(always)]
    fn transpose(self) -> Self {
        let [a, b, c] = self.0;
        M([
            V {
                x: a.x,
                y: b.x,
                z: c.x,
            },
            V {
                x: a.y,
                y: b.y,
                z: c.y,
            },
            V {
                x: a.z,
                y: b.z,
                z: c.z,
            },
        ])
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        M([
            self.0[0].add(o.0[0]),
            self.0[1].add(o.0[1]),
            self.0[2].add(o.0[2]),
        ])
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        M([
            self.0[0].sub(o.0[0]),
            self.0[1].sub(o.0[1]),
            self.0[2].sub(o.0[2]),
        ])
    }
    #[inline(always)]
    fn scale(self, s: S) -> Self {
        M([self.0[0].scale(s), self.0[1].scale(s), self.0[2].scale(s)])
    }
    #[inline(always)]
    fn select(pick: S::Mask, a: Self, b: Self) -> Self {
        M([
            V::select(pick, a.0[0], b.0[0]),
            V::select(pick, a.0[1], b.0[1]),
            V::select(pick, a.0[2], b.0[2]),
        ])
    }
    /// `a bᵀ`.
    #[inline(always)]
    fn outer(a: V<S>, b: V<S>) -> Self {
        M([a.scale(b.x), a.scale(b.y), a.scale(b.z)])
    }
}

/// One decoded 6D rotation per lane, with what the reverse pass needs (as `super::Decoded`).
#[derive(Clone, Copy)]
struct Decoded<S> {
    m: M<S>,
    c0: V<S>,
    c1: V<S>,
    b: V<S>,
    na: S,
    nu: S,
}

#[inline(always)]
fn decode<S: Simd>(a: V<S>, b: V<S>) -> Decoded<S> {
    let floor = S::splat(NORM_FLOOR);
    let na = a.dot(a).sqrt().max(floor);
    let c0 = a.div(na);
    let u = b.sub(c0.scale(c0.dot(b)));
    let nu = u.dot(u).sqrt().max(floor);
    let c1 = u.div(nu);
    Decoded {
        m: M([c0, c1, c0.cross(c1)]),
        c0,
        c1,
        b,
        na,
        nu,
    }
}

/// ∂L/∂(6D) of each lane from its ∂L/∂M (as `super::decode_backward`).
#[inline(always)]
fn decode_backward<S: Simd>(d: &Decoded<S>, dm: M<S>) -> (V<S>, V<S>) {
    let floor = S::splat(NORM_FLOOR);
    let [dmx, dmy, dmz] = dm.0;
    let mut dc0 = dmx.add(d.c1.cross(dmz));
    let dc1 = dmy.add(dmz.cross(d.c0));
    let du = V::select(
        d.nu.gt(floor),
        dc1.sub(d.c1.scale(d.c1.dot(dc1))).div(d.nu),
        dc1.div(d.nu),
    );
    let c0_du = d.c0.dot(du);
    let db = du.sub(d.c0.scale(c0_du));
    dc0 = dc0.sub(du.scale(d.c0.dot(d.b)).add(d.b.scale(c0_du)));
    let da = V::select(
        d.na.gt(floor),
        dc0.sub(d.c0.scale(d.c0.dot(dc0))).div(d.na),
        dc0.div(d.na),
    );
    (da, db)
}

/// Channels `i..i + 3` of the LANES rows of `x`, one row per lane.
#[inline(always)]
fn gather3<S: Simd>(x: &[f32], i: usize) -> V<S> {
    let mut v = [[0.0; LANES]; 3];
    for l in 0..LANES {
        for (c, v) in v.iter_mut().enumerate() {
            v[l] = x[l * MOTION_DIM + i + c];
        }
    }
    V {
        x: S::from_array(v[0]),
        y: S::from_array(v[1]),
        z: S::from_array(v[2]),
    }
}

/// What the frames of one block (`LANES` frames from a multiple of `LANES`) measured, in lane
/// layout, a masked entry zero: made once per window in [`Guidance::new`], since the refinement
/// reads it every iteration.
pub(super) struct Block {
    measured: [[f32; LANES]; NUM_PAIRS],
    weight: [[f32; LANES]; NUM_PAIRS],
    /// Per sensor: the orientation's columns' x, y, z, one frame per lane.
    orientations: [[[f32; LANES]; 9]; ROOT_SENSOR],
    oriented: [[bool; LANES]; ROOT_SENSOR],
}

impl Block {
    /// The blocks of every group of `LANES` frames of `g`; the lanes of a last, partial group
    /// that have no frame weigh nothing.
    pub(super) fn all(g: &Guidance) -> Vec<Block> {
        (0..g.measured.len().div_ceil(LANES))
            .map(|b| Block::new(g, b * LANES))
            .collect()
    }

    fn new(g: &Guidance, n0: usize) -> Block {
        let mut block = Block {
            measured: [[0.0; LANES]; NUM_PAIRS],
            weight: [[0.0; LANES]; NUM_PAIRS],
            orientations: [[[0.0; LANES]; 9]; ROOT_SENSOR],
            oriented: [[false; LANES]; ROOT_SENSOR],
        };
        for l in 0..LANES.min(g.measured.len() - n0) {
            let n = n0 + l;
            for k in 0..NUM_PAIRS {
                block.weight[k][l] = g.mask[n][k];
                if g.mask[n][k] != 0.0 {
                    block.measured[k][l] = g.measured[n][k];
                }
            }
            for s in 0..ROOT_SENSOR {
                if g.orientation_mask[n][s] {
                    block.oriented[s][l] = true;
                    for (i, v) in g.orientations[n][s].to_cols_array().into_iter().enumerate() {
                        block.orientations[s][i][l] = v;
                    }
                }
            }
        }
        block
    }
}

/// A [`Block`] in registers.
struct Targets<S: Simd> {
    measured: [S; NUM_PAIRS],
    weight: [S; NUM_PAIRS],
    orientations: [M<S>; ROOT_SENSOR],
    oriented: [S::Mask; ROOT_SENSOR],
}

impl<S: Simd> Targets<S> {
    // (no closures or array maps here: they would not be compiled for AVX2 with the rest)
    #[inline(always)]
    fn load(b: &Block) -> Self {
        let mut t = Targets {
            measured: [S::splat(0.0); NUM_PAIRS],
            weight: [S::splat(0.0); NUM_PAIRS],
            orientations: [M::splat(Mat3::ZERO); ROOT_SENSOR],
            oriented: [S::mask([false; LANES]); ROOT_SENSOR],
        };
        for k in 0..NUM_PAIRS {
            t.measured[k] = S::from_array(b.measured[k]);
            t.weight[k] = S::from_array(b.weight[k]);
        }
        for s in 0..ROOT_SENSOR {
            t.oriented[s] = S::mask(b.oriented[s]);
            let o = &b.orientations[s];
            for c in 0..3 {
                t.orientations[s].0[c] = V {
                    x: S::from_array(o[3 * c]),
                    y: S::from_array(o[3 * c + 1]),
                    z: S::from_array(o[3 * c + 2]),
                };
            }
        }
        t
    }
}

/// The chain's arrays of one block, kept from block to block: each block writes the entries of
/// the joints it reads before it reads them, so only the gradients' sums start again from zero
/// (a fresh set of arrays a block was 40 KB of stores, a tenth of the pass).
struct Chain<S: Simd> {
    dec: [Decoded<S>; NUM_JOINTS],
    g: [M<S>; NUM_JOINTS],
    p: [V<S>; NUM_JOINTS],
    dg: [M<S>; NUM_JOINTS],
    dp: [V<S>; NUM_JOINTS],
}

impl<S: Simd> Chain<S> {
    #[inline(always)]
    fn new() -> Self {
        Chain {
            dec: [decode(V::zero(), V::zero()); NUM_JOINTS],
            // the root's: at the origin with identity rotation, never written
            g: [M::splat(Mat3::IDENTITY); NUM_JOINTS],
            p: [V::zero(); NUM_JOINTS],
            dg: [M::splat(Mat3::ZERO); NUM_JOINTS],
            dp: [V::zero(); NUM_JOINTS],
        }
    }
}

impl Guidance {
    /// The loss of every frame at its x̂₀ rows `x` (frame-major rows of 151) into `loss` (one a
    /// frame) and `∂L/∂x` into `grad` (the layout of `x`), `LANES` frames at a time on the
    /// instruction-set path `isa`; a last group of fewer frames runs as a whole block whose
    /// missing lanes repeat its last frame and weigh nothing.
    pub(super) fn frames(&self, isa: Isa, x: &[f32], grad: &mut [f32], loss: Option<&mut [f32]>) {
        assert!(
            x.len() == self.measured.len() * MOTION_DIM && grad.len() == x.len(),
            "lanes: shapes"
        );
        #[cfg(target_arch = "x86_64")]
        if isa != Isa::Portable {
            // SAFETY: `isa` is a path `Isa::available` found, so the CPU has AVX2 and FMA.
            return unsafe { self.frames_avx2(x, grad, loss) };
        }
        let _ = isa;
        self.frames_on::<Lanes>(x, grad, loss)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn frames_avx2(&self, x: &[f32], grad: &mut [f32], loss: Option<&mut [f32]>) {
        self.frames_on::<simd::Avx2>(x, grad, loss)
    }

    #[inline(always)]
    fn frames_on<S: Simd>(&self, x: &[f32], grad: &mut [f32], mut loss: Option<&mut [f32]>) {
        let mut chain = Chain::<S>::new();
        let block = LANES * MOTION_DIM;
        for (b, (x, grad)) in x.chunks(block).zip(grad.chunks_mut(block)).enumerate() {
            let n = b * LANES;
            let frames = x.len() / MOTION_DIM;
            let l = if frames == LANES {
                self.frames_in(&mut chain, n, x, grad)
            } else {
                let (mut xs, mut gs) = ([0.0f32; LANES * MOTION_DIM], [0.0f32; LANES * MOTION_DIM]);
                let last = &x[x.len() - MOTION_DIM..];
                for (l, row) in xs.chunks_exact_mut(MOTION_DIM).enumerate() {
                    row.copy_from_slice(
                        x.get(l * MOTION_DIM..(l + 1) * MOTION_DIM).unwrap_or(last),
                    );
                }
                let l = self.frames_in(&mut chain, n, &xs, &mut gs);
                grad.copy_from_slice(&gs[..grad.len()]);
                l
            };
            if let Some(loss) = loss.as_deref_mut() {
                loss[b * LANES..][..frames].copy_from_slice(&l[..frames]);
            }
        }
    }

    /// One block of `LANES` frames from `n0` (a multiple of `LANES`): their losses, and
    /// `∂L/∂x` into `grad`.
    #[inline(always)]
    fn frames_in<S: Simd>(
        &self,
        chain: &mut Chain<S>,
        n0: usize,
        x: &[f32],
        grad: &mut [f32],
    ) -> [f32; LANES] {
        assert!(x.len() == LANES * MOTION_DIM && grad.len() == x.len());
        let target = Targets::<S>::load(&self.blocks[n0 / LANES]);
        let tw = self.full_window as f32;
        // forward: the chain from the root at the origin with identity rotation
        let Chain { dec, g, p, dg, dp } = chain;
        for &j in &self.needed {
            dg[j] = M::splat(Mat3::ZERO);
            dp[j] = V::zero();
        }
        for &j in &self.needed[1..] {
            let par = PARENTS[j].expect("non-root");
            let d = decode(gather3(x, 6 * j), gather3(x, 6 * j + 3));
            p[j] = p[par].add(g[par].apply(V::splat(self.bones[j])));
            g[j] = if self.root_relative {
                d.m
            } else {
                g[par].mat(d.m)
            };
            dec[j] = d;
        }
        let mut site = [V::zero(); NUM_SENSORS];
        for (site, terms) in site.iter_mut().zip(&self.sites) {
            for &(j, w, off) in terms {
                *site = site.add(p[j].add(g[j].apply(V::splat(off))).scale(S::splat(w)));
            }
        }
        // the loss and its gradient with respect to the sites and the sensor joints' rotations
        let dist_scale = S::splat(1e4 / (36.0 * tw));
        let mut loss = S::splat(0.0);
        let mut d_site = [V::zero(); NUM_SENSORS];
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            let delta = site[i].sub(site[j]);
            let d = delta.dot(delta).add(S::splat(1e-12)).sqrt();
            let e = d.sub(target.measured[k]);
            let (h, c) = (self.outlier_from[k], self.outlier_scale[k]);
            let inlier = e.ge(S::splat(-h));
            // past the band, the fading pull of the per-frame pass (u = −e − h, r = c / (c + u))
            let u = S::splat(0.0).sub(e).sub(S::splat(h));
            let r = S::splat(c).div(S::splat(c).add(u));
            let bounded = S::splat(h).mul(S::splat(h).add(S::splat(2.0).mul(u).mul(r)));
            let l2 = S::select(inlier, e.mul(e), bounded);
            let fading = S::splat(-2.0 * h).mul(r.mul(r));
            let de = S::select(inlier, S::splat(2.0).mul(e), fading);
            let scale = dist_scale.mul(target.weight[k]);
            loss = loss.add(scale.mul(l2));
            let gd = scale.mul(de).div(d);
            d_site[i] = d_site[i].add(delta.scale(gd));
            d_site[j] = d_site[j].sub(delta.scale(gd));
        }
        let wo = self.orientation_weight / tw;
        if wo != 0.0 {
            for s in 0..ROOT_SENSOR {
                let on = target.oriented[s];
                let sj = SENSOR_JOINTS[s];
                let diff = g[sj].sub(target.orientations[s]);
                let [a, b, c] = diff.0;
                let sq = a.dot(a).add(b.dot(b)).add(c.dot(c));
                loss = S::select(on, loss.add(S::splat(wo).mul(sq)), loss);
                let added = dg[sj].add(diff.scale(S::splat(2.0 * wo)));
                dg[sj] = M::select(on, added, dg[sj]);
            }
        }
        let wh = self.hinge_weight / tw;
        if wh != 0.0 {
            for &(j, c, axis, axis_in_child) in &self.hinges {
                let (axis, axis_in_child) = (V::splat(axis), V::splat(axis_in_child));
                let e = g[c].apply(axis_in_child).sub(g[j].apply(axis));
                loss = loss.add(S::splat(wh).mul(e.dot(e)));
                dg[j] = dg[j].add(M::outer(e.scale(S::splat(-2.0 * wh)), axis));
                dg[c] = dg[c].add(M::outer(e.scale(S::splat(2.0 * wh)), axis_in_child));
            }
        }
        // reverse: sites → joints → up the chain → each joint's 6D
        for (s, terms) in self.sites.iter().enumerate() {
            for &(j, w, off) in terms {
                let wd = d_site[s].scale(S::splat(w));
                dp[j] = dp[j].add(wd);
                dg[j] = dg[j].add(M::outer(wd, V::splat(off)));
            }
        }
        grad.fill(0.0);
        for &j in self.needed[1..].iter().rev() {
            let par = PARENTS[j].expect("non-root");
            let d = &dec[j];
            let dpj = dp[j];
            dp[par] = dp[par].add(dpj);
            dg[par] = dg[par].add(M::outer(dpj, V::splat(self.bones[j])));
            let dm = if self.root_relative {
                dg[j]
            } else {
                dg[par] = dg[par].add(dg[j].mat(d.m.transpose()));
                g[par].transpose().mat(dg[j])
            };
            let (da, db) = decode_backward(d, dm);
            let parts = [
                da.x.to_array(),
                da.y.to_array(),
                da.z.to_array(),
                db.x.to_array(),
                db.y.to_array(),
                db.z.to_array(),
            ];
            for l in 0..LANES {
                for (c, part) in parts.iter().enumerate() {
                    grad[l * MOTION_DIM + 6 * j + c] = part[l];
                }
            }
        }
        loss.to_array()
    }
}
