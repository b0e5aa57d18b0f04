//! The link-frame network: one small MLP per distance link on the point in the link's own
//! frame, y = world_from_link_k(q)⁻¹ · x. The distance between x and link k depends on q only
//! through the link's pose, d_k(q, x) = f_k(y), and so do the paper's stochastic targets (the
//! mean and spread of the noisy distance samples, §IV-A); the exact forward kinematics in
//! front of f_k ([`crate::LinkFrameSdf`]) gives ∂μ/∂q by the chain rule instead of a network
//! that has to learn the kinematics inside its weights.
//!
//! Per link, with the link's enclosing sphere (centre c, radius R, link frame) and a length
//! scale S = R + the near region:
//!
//! * v = (y − c) / S, warped radially, w = v · ρ(|v|)/|v| with ρ(t) = t for t ≤ 1 and
//!   1 + ln t beyond (C¹): the far field, out to the training region's reach of metres,
//!   takes a few units of input instead of tens;
//! * encoding [w, sin(2ˡπ w), cos(2ˡπ w)], l = 0 … L − 1 (3 + 6L inputs);
//! * `depth` ReLU layers of `hidden` units, a linear mean head o_μ and a std head o_σ;
//! * μ = |y − c| − R + S · o_μ (the network learns the residual over the distance to the
//!   enclosing sphere, a lower bound of the true distance, bounded and smooth far away);
//!   σ = softplus(o_σ) + [`STD_FLOOR_M`].
//!
//! f32 over `gemm`, PyTorch `nn.Linear` layout.

use rand::Rng;

use crate::linalg::{matmul, Mat};
use crate::mlp::{softplus, Linear, STD_FLOOR_M};

/// The input encoding of one link network: the warp and its Fourier features.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoding {
    /// Centre of the link's enclosing sphere in the link frame (m).
    pub centre_in_link: [f32; 3],
    /// Radius R of the link's enclosing sphere (m): μ = |y − c| − R + S·o_μ.
    pub radius_m: f32,
    /// The length scale S (m): the enclosing radius plus the near region.
    pub scale_m: f32,
    /// Octaves L of the Fourier features.
    pub octaves: usize,
}

impl Encoding {
    /// Inputs of the first layer: 3 + 6L.
    pub fn dim(&self) -> usize {
        3 + 6 * self.octaves
    }

    /// The warped, scaled coordinates w of a link-frame point and ∂w/∂y (row-major 3 × 3).
    #[inline]
    pub fn warp(&self, y: [f32; 3]) -> ([f32; 3], [[f32; 3]; 3]) {
        let s = self.scale_m;
        let v = [
            (y[0] - self.centre_in_link[0]) / s,
            (y[1] - self.centre_in_link[1]) / s,
            (y[2] - self.centre_in_link[2]) / s,
        ];
        let t = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if t <= 1.0 {
            let i = 1.0 / s;
            return (v, [[i, 0.0, 0.0], [0.0, i, 0.0], [0.0, 0.0, i]]);
        }
        // w = v · g(t), g = ρ(t)/t; ∂w/∂v = g I + t g′ v̂ v̂ᵀ, g′ = (ρ′ t − ρ)/t².
        let rho = 1.0 + t.ln();
        let g = rho / t;
        let dg = (1.0 - rho) / (t * t);
        let mut jac = [[0.0f32; 3]; 3];
        for (a, row) in jac.iter_mut().enumerate() {
            for (b, o) in row.iter_mut().enumerate() {
                let eye = if a == b { g } else { 0.0 };
                *o = (eye + dg * v[a] * v[b] / t) / s;
            }
        }
        ([v[0] * g, v[1] * g, v[2] * g], jac)
    }

    /// Writes the encoding of warped coordinates `w` into `out` (`dim()` values).
    #[inline]
    pub fn features(&self, w: [f32; 3], out: &mut [f32]) {
        out[..3].copy_from_slice(&w);
        let mut f = std::f32::consts::PI;
        for l in 0..self.octaves {
            for a in 0..3 {
                let (sn, cs) = (f * w[a]).sin_cos();
                out[3 + 6 * l + a] = sn;
                out[3 + 6 * l + 3 + a] = cs;
            }
            f *= 2.0;
        }
    }

    /// ∂o/∂w from ∂o/∂(features) `g` (`dim()` values) at warped coordinates `w`.
    #[inline]
    pub fn features_vjp(&self, w: [f32; 3], g: &[f32]) -> [f32; 3] {
        let mut out = [g[0], g[1], g[2]];
        let mut f = std::f32::consts::PI;
        for l in 0..self.octaves {
            for a in 0..3 {
                let (sn, cs) = (f * w[a]).sin_cos();
                out[a] += f * (cs * g[3 + 6 * l + a] - sn * g[3 + 6 * l + 3 + a]);
            }
            f *= 2.0;
        }
        out
    }
}

/// Activations of one forward pass (reused; grows as needed).
#[derive(Clone, Debug, Default)]
pub struct LinkCache {
    rows: usize,
    /// Encoded inputs `[rows, dim]`.
    pub input: Vec<f32>,
    h: Vec<Vec<f32>>,
    /// Head outputs `[rows, 2]`: o_μ, o_σ (before the residual base and the softplus).
    pub out: Vec<f32>,
    grad: Vec<f32>,
    grad2: Vec<f32>,
}

/// One link's network: hidden ReLU layers and a two-output head (o_μ, o_σ).
#[derive(Clone, Debug)]
pub struct LinkNet {
    /// Hidden layers, first one on the encoding.
    pub layers: Vec<Linear>,
    /// The head: row 0 is the mean head, row 1 the std head (saved as two tensors).
    pub head: Linear,
}

impl LinkNet {
    /// A freshly initialised network (PyTorch default init; the std head starts at
    /// `initial_std_m`, the mean head's weights scaled by 0.1 so the residual starts small).
    pub fn new<R: Rng + ?Sized>(
        input_dim: usize,
        hidden: usize,
        depth: usize,
        initial_std_m: f32,
        rng: &mut R,
    ) -> Self {
        let mut layers = Vec::with_capacity(depth);
        let mut n_in = input_dim;
        for _ in 0..depth {
            layers.push(Linear::init(n_in, hidden, rng));
            n_in = hidden;
        }
        let mut head = Linear::init(hidden, 2, rng);
        for w in head.weight.iter_mut() {
            *w *= 0.1;
        }
        head.bias[0] = 0.0;
        head.bias[1] = (initial_std_m.exp() - 1.0).ln();
        Self { layers, head }
    }

    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.head.n_in
    }

    /// Inputs.
    pub fn input_dim(&self) -> usize {
        self.layers.first().map_or(self.head.n_in, |l| l.n_in)
    }

    /// All layers, the head last.
    pub fn all_layers(&self) -> impl Iterator<Item = &Linear> {
        self.layers.iter().chain(std::iter::once(&self.head))
    }

    /// All layers mutably, the head last.
    pub fn all_layers_mut(&mut self) -> impl Iterator<Item = &mut Linear> {
        self.layers.iter_mut().chain(std::iter::once(&mut self.head))
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.all_layers().map(|l| l.weight.len() + l.bias.len()).sum()
    }

    /// Forward pass over `rows` encoded inputs (`cache.input`, `[rows, dim]`, filled by the
    /// caller); head outputs in `cache.out`.
    pub fn forward(&self, rows: usize, cache: &mut LinkCache) {
        assert_eq!(cache.input.len(), rows * self.input_dim(), "input size");
        cache.rows = rows;
        cache.h.resize(self.layers.len(), Vec::new());
        for l in 0..self.layers.len() {
            let mut out = std::mem::take(&mut cache.h[l]);
            out.resize(rows * self.layers[l].n_out, 0.0);
            {
                let x: &[f32] = if l == 0 { &cache.input } else { &cache.h[l - 1] };
                self.layers[l].forward(x, rows, &mut out, 1);
            }
            out.iter_mut().for_each(|v| *v = v.max(0.0));
            cache.h[l] = out;
        }
        cache.out.resize(rows * 2, 0.0);
        let last: &[f32] = cache.h.last().map_or(&cache.input, |h| h);
        self.head.forward(last, rows, &mut cache.out, 1);
    }

    /// Backward pass from ∂L/∂(o_μ, o_σ) (`d_out`, `[rows, 2]`) of the last forward pass:
    /// accumulates into `grads` (one `(dW, db)` per layer, head last).
    pub fn backward(&self, cache: &mut LinkCache, d_out: &[f32], grads: &mut [(Vec<f32>, Vec<f32>)]) {
        let rows = cache.rows;
        let depth = self.layers.len();
        let hid = self.hidden();
        let last: &[f32] = cache.h.last().map_or(&cache.input, |h| h);
        {
            let (dw, db) = &mut grads[depth];
            matmul(dw, Mat::t(d_out, rows, 2), Mat::new(last, rows, hid), true, 1);
            for r in d_out.chunks(2) {
                db[0] += r[0];
                db[1] += r[1];
            }
        }
        let mut dh = std::mem::take(&mut cache.grad);
        dh.resize(rows * hid, 0.0);
        matmul(&mut dh, Mat::new(d_out, rows, 2), Mat::new(&self.head.weight, 2, hid), false, 1);
        let mut dx = std::mem::take(&mut cache.grad2);
        for l in (0..depth).rev() {
            for (g, &h) in dh.iter_mut().zip(&cache.h[l]) {
                if h <= 0.0 {
                    *g = 0.0;
                }
            }
            let (x, n_in): (&[f32], usize) =
                if l == 0 { (&cache.input, self.input_dim()) } else { (&cache.h[l - 1], hid) };
            let (dw, db) = &mut grads[l];
            matmul(dw, Mat::t(&dh, rows, hid), Mat::new(x, rows, n_in), true, 1);
            for r in dh.chunks(hid) {
                for (b, g) in db.iter_mut().zip(r) {
                    *b += g;
                }
            }
            if l > 0 {
                dx.resize(rows * hid, 0.0);
                matmul(&mut dx, Mat::new(&dh, rows, hid), Mat::new(&self.layers[l].weight, hid, n_in), false, 1);
                std::mem::swap(&mut dh, &mut dx);
            }
        }
        cache.grad = dh;
        cache.grad2 = dx;
    }

    /// ∂o_μ/∂(encoding) for every row of the last forward pass, into `out` (`[rows, dim]`):
    /// reverse mode, one matrix product per layer for all rows.
    pub fn mean_input_gradient(&self, cache: &mut LinkCache, out: &mut Vec<f32>) {
        let rows = cache.rows;
        let hid = self.hidden();
        let depth = self.layers.len();
        let d_in = self.input_dim();
        out.resize(rows * d_in, 0.0);
        if depth == 0 {
            for r in out.chunks_mut(d_in) {
                r.copy_from_slice(&self.head.weight[..d_in]);
            }
            return;
        }
        let mut g = std::mem::take(&mut cache.grad);
        g.resize(rows * hid, 0.0);
        for r in g.chunks_mut(hid) {
            r.copy_from_slice(&self.head.weight[..hid]);
        }
        let mut g2 = std::mem::take(&mut cache.grad2);
        for l in (0..depth).rev() {
            for (v, &h) in g.iter_mut().zip(&cache.h[l]) {
                if h <= 0.0 {
                    *v = 0.0;
                }
            }
            let n_in = if l == 0 { d_in } else { hid };
            if l == 0 {
                matmul(out, Mat::new(&g, rows, hid), Mat::new(&self.layers[0].weight, hid, n_in), false, 1);
            } else {
                g2.resize(rows * hid, 0.0);
                matmul(&mut g2, Mat::new(&g, rows, hid), Mat::new(&self.layers[l].weight, hid, n_in), false, 1);
                std::mem::swap(&mut g, &mut g2);
            }
        }
        cache.grad = g;
        cache.grad2 = g2;
    }

    /// Zeroed gradients, one `(dW, db)` per layer, head last.
    pub fn zero_grads(&self) -> Vec<(Vec<f32>, Vec<f32>)> {
        self.all_layers().map(|l| (vec![0.0; l.weight.len()], vec![0.0; l.bias.len()])).collect()
    }
}

/// σ from the std head's output.
#[inline]
pub fn std_of(o_sigma: f32) -> f32 {
    softplus(o_sigma) + STD_FLOOR_M
}

/// Adam over a [`LinkNet`] (PyTorch defaults β = (0.9, 0.999), ε = 1e-8).
#[derive(Clone, Debug)]
pub struct LinkAdam {
    /// Learning rate.
    pub lr: f32,
    /// Steps taken.
    pub step: u64,
    /// First moments, layout of [`LinkNet::zero_grads`].
    pub m: Vec<(Vec<f32>, Vec<f32>)>,
    /// Second moments.
    pub v: Vec<(Vec<f32>, Vec<f32>)>,
}

impl LinkAdam {
    /// A new optimiser for `net`.
    pub fn new(net: &LinkNet, lr: f32) -> Self {
        Self { lr, step: 0, m: net.zero_grads(), v: net.zero_grads() }
    }

    /// One update with gradients `g` (already averaged over the batch).
    pub fn update(&mut self, net: &mut LinkNet, g: &[(Vec<f32>, Vec<f32>)]) {
        self.step += 1;
        let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
        let t = self.step.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - b1.powi(t);
        let bc2 = 1.0 - b2.powi(t);
        let step = self.lr / bc1;
        for (li, layer) in net.all_layers_mut().enumerate() {
            let (gw, gb) = &g[li];
            let (mw, mb) = &mut self.m[li];
            let (vw, vb) = &mut self.v[li];
            for (p, g, m, v) in [(&mut layer.weight, gw, mw, vw), (&mut layer.bias, gb, mb, vb)] {
                for (((p, &g), m), v) in p.iter_mut().zip(g.iter()).zip(m.iter_mut()).zip(v.iter_mut()) {
                    *m = b1 * *m + (1.0 - b1) * g;
                    *v = b2 * *v + (1.0 - b2) * g * g;
                    *p -= step * *m / ((*v / bc2).sqrt() + eps);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn enc() -> Encoding {
        Encoding { centre_in_link: [0.05, -0.02, 0.1], radius_m: 0.15, scale_m: 0.3, octaves: 3 }
    }

    /// o_μ of one point through warp, features and network.
    fn o_mu(net: &LinkNet, e: &Encoding, y: [f32; 3]) -> f32 {
        let mut c = LinkCache::default();
        c.input.resize(e.dim(), 0.0);
        let (w, _) = e.warp(y);
        e.features(w, &mut c.input);
        net.forward(1, &mut c);
        c.out[0]
    }

    /// ∂o_μ/∂y (reverse mode through the network, the features and the warp) against central
    /// differences, inside the unwarped ball and in the log-warped far field.
    #[test]
    fn mean_gradient_matches_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let e = enc();
        let net = LinkNet::new(e.dim(), 16, 2, 0.02, &mut rng);
        for y in [[0.1f32, 0.05, 0.12], [0.9, -0.7, 1.3], [-2.0, 0.3, 0.4]] {
            let mut c = LinkCache::default();
            c.input.resize(e.dim(), 0.0);
            let (w, jac) = e.warp(y);
            e.features(w, &mut c.input);
            net.forward(1, &mut c);
            let mut g = Vec::new();
            net.mean_input_gradient(&mut c, &mut g);
            let gw = e.features_vjp(w, &g);
            let gy: Vec<f32> = (0..3).map(|b| (0..3).map(|a| gw[a] * jac[a][b]).sum()).collect();
            for b in 0..3 {
                let h = 1e-3f32;
                let (mut p, mut m) = (y, y);
                p[b] += h;
                m[b] -= h;
                let fd = (o_mu(&net, &e, p) - o_mu(&net, &e, m)) / (2.0 * h);
                assert!((fd - gy[b]).abs() < 2e-2 * (1.0 + fd.abs()), "y {y:?} axis {b}: fd {fd} vs {}", gy[b]);
            }
        }
    }

    /// The warp is continuous at |v| = 1 and its Jacobian there is the identity / S from both
    /// sides (C¹).
    #[test]
    fn warp_is_c1_at_the_near_region() {
        let e = enc();
        let c = e.centre_in_link;
        let inside = [c[0] + 0.3 * 0.999, c[1], c[2]];
        let outside = [c[0] + 0.3 * 1.001, c[1], c[2]];
        let (wi, ji) = e.warp(inside);
        let (wo, jo) = e.warp(outside);
        assert!((wi[0] - wo[0]).abs() < 3e-3);
        for a in 0..3 {
            for b in 0..3 {
                assert!((ji[a][b] - jo[a][b]).abs() < 0.02, "{a}{b}: {} {}", ji[a][b], jo[a][b]);
            }
        }
    }

    /// The parameter gradients of the backward pass against central differences of a linear
    /// loss on both heads.
    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let e = enc();
        let mut net = LinkNet::new(e.dim(), 8, 2, 0.02, &mut rng);
        let rows = 3;
        let mut input = vec![0.0; rows * e.dim()];
        for (r, chunk) in input.chunks_mut(e.dim()).enumerate() {
            e.features(e.warp([0.1 * r as f32, 0.2, -0.1]).0, chunk);
        }
        let coef = [0.7f32, -0.3, 0.2, 0.5, -1.1, 0.4];
        let loss = |net: &LinkNet| {
            let mut c = LinkCache { input: input.clone(), ..Default::default() };
            net.forward(rows, &mut c);
            c.out.iter().zip(&coef).map(|(o, k)| o * k).sum::<f32>()
        };
        let mut c = LinkCache { input: input.clone(), ..Default::default() };
        net.forward(rows, &mut c);
        let mut g = net.zero_grads();
        net.backward(&mut c, &coef, &mut g);
        for (li, idx) in [(0usize, 5usize), (1, 9), (2, 3)] {
            let h = 1e-2f32;
            let orig = net.all_layers().nth(li).unwrap().weight[idx];
            net.all_layers_mut().nth(li).unwrap().weight[idx] = orig + h;
            let lp = loss(&net);
            net.all_layers_mut().nth(li).unwrap().weight[idx] = orig - h;
            let lm = loss(&net);
            net.all_layers_mut().nth(li).unwrap().weight[idx] = orig;
            let fd = (lp - lm) / (2.0 * h);
            assert!((fd - g[li].0[idx]).abs() < 1e-2 * (1.0 + fd.abs()), "layer {li}: fd {fd} vs {}", g[li].0[idx]);
        }
    }
}
