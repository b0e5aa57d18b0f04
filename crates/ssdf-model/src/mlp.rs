//! The paper's network (§V-A, Fig. 3): input 3·(n + 3) = [q, x, sin(q, x), cos(q, x)], four
//! fully connected 256-wide ReLU layers, a linear mean head (256 → K) and a linear + softplus
//! standard-deviation head (256 → K). f32; forward, backward, Adam, a forward-mode Jacobian
//! of the mean with respect to q and reverse-mode gradients of single (row, link) means with
//! respect to q and x, over `gemm`.

use rand::Rng;

use crate::linalg::{matmul, Mat};

/// Width of the hidden layers.
pub const HIDDEN: usize = 256;
/// Number of hidden layers.
pub const DEPTH: usize = 4;
/// Added to the softplus of the std head so σ never reaches 0 (m).
pub const STD_FLOOR_M: f32 = 1e-4;

/// A fully connected layer, PyTorch `nn.Linear` layout: `weight` is `[out, in]` row-major.
#[derive(Clone, Debug)]
pub struct Linear {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// `[n_out, n_in]` row-major.
    pub weight: Vec<f32>,
    /// `[n_out]`.
    pub bias: Vec<f32>,
}

impl Linear {
    /// PyTorch's default initialisation: weight and bias uniform in ±1/√n_in.
    pub fn init<R: Rng + ?Sized>(n_in: usize, n_out: usize, rng: &mut R) -> Self {
        let b = 1.0 / (n_in as f32).sqrt();
        Self {
            n_in,
            n_out,
            weight: (0..n_in * n_out).map(|_| rng.gen_range(-b..b)).collect(),
            bias: (0..n_out).map(|_| rng.gen_range(-b..b)).collect(),
        }
    }

    /// `out = x·Wᵀ + b` for `rows` rows.
    pub(crate) fn forward(&self, x: &[f32], rows: usize, out: &mut [f32], threads: usize) {
        matmul(out, Mat::new(x, rows, self.n_in), Mat::t(&self.weight, self.n_out, self.n_in), false, threads);
        for r in out.chunks_mut(self.n_out) {
            for (o, b) in r.iter_mut().zip(&self.bias) {
                *o += b;
            }
        }
    }
}

/// Number of inputs for `n_q` joints: q, x and the sine and cosine of all of them.
pub fn input_dim(n_q: usize) -> usize {
    3 * (n_q + 3)
}

/// Writes the positional encoding [q, x, sin(q, x), cos(q, x)] of one (q, x) pair into `out`.
#[inline]
pub fn encode(q: &[f32], x: &[f32; 3], out: &mut [f32]) {
    let n = q.len() + 3;
    debug_assert_eq!(out.len(), 3 * n);
    for (i, v) in q.iter().chain(x.iter()).enumerate() {
        out[i] = *v;
        out[n + i] = v.sin();
        out[2 * n + i] = v.cos();
    }
}

/// Encodes many rows ([`encode`] each): `q_of(i)` gives row i's configuration; the sines and
/// cosines of a configuration are reused while consecutive rows share it (a planner's batch
/// holds one configuration and hundreds of points: 6 of 22 sines and cosines per row instead
/// of 22). Bit-identical to [`encode`] row by row.
pub fn encode_rows<'a>(
    rows: usize,
    q_of: impl Fn(usize) -> &'a [f32],
    x_of: impl Fn(usize) -> [f32; 3],
    out: &mut [f32],
) {
    if rows == 0 {
        return;
    }
    let n_q = q_of(0).len();
    let n = n_q + 3;
    debug_assert_eq!(out.len(), rows * 3 * n);
    let mut last: Option<&[f32]> = None;
    let mut trig = vec![0.0f32; 2 * n_q];
    for r in 0..rows {
        let q = q_of(r);
        if last != Some(q) {
            for (i, v) in q.iter().enumerate() {
                trig[i] = v.sin();
                trig[n_q + i] = v.cos();
            }
            last = Some(q);
        }
        let o = &mut out[r * 3 * n..(r + 1) * 3 * n];
        o[..n_q].copy_from_slice(q);
        o[n..n + n_q].copy_from_slice(&trig[..n_q]);
        o[2 * n..2 * n + n_q].copy_from_slice(&trig[n_q..]);
        for (a, v) in x_of(r).iter().enumerate() {
            o[n_q + a] = *v;
            o[n + n_q + a] = v.sin();
            o[2 * n + n_q + a] = v.cos();
        }
    }
}

/// Numerically stable softplus.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Activations kept from a forward pass (reused across calls; grows as needed).
#[derive(Default, Clone, Debug)]
pub struct Cache {
    rows: usize,
    input: Vec<f32>,
    /// Post-ReLU activations of each hidden layer.
    h: Vec<Vec<f32>>,
    /// Mean head output `[rows, K]`.
    pub mean: Vec<f32>,
    /// Std head pre-activation `[rows, K]`.
    pub std_pre: Vec<f32>,
    /// Std head output (softplus + [`STD_FLOOR_M`]) `[rows, K]`.
    pub std: Vec<f32>,
    tangent: Vec<f32>,
    tangent2: Vec<f32>,
}

/// Gradients of every parameter, same layout as the network.
#[derive(Clone, Debug)]
pub struct Grads {
    /// One `(dW, db)` per layer: trunk layers, then mean head, then std head.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
}

/// The stochastic SDF network.
#[derive(Clone, Debug)]
pub struct StochasticSdfNet {
    /// Number of joints in q.
    pub n_q: usize,
    /// Number of links K.
    pub n_links: usize,
    /// The four hidden layers.
    pub trunk: Vec<Linear>,
    /// Mean head.
    pub mean: Linear,
    /// Standard-deviation head (before softplus).
    pub std: Linear,
}

impl StochasticSdfNet {
    /// A freshly initialised network (PyTorch default init; the std head's bias starts at
    /// softplus⁻¹(`initial_std_m`) so training starts from a sensible noise level).
    pub fn new<R: Rng + ?Sized>(n_q: usize, n_links: usize, initial_std_m: f32, rng: &mut R) -> Self {
        let mut trunk = Vec::with_capacity(DEPTH);
        let mut n_in = input_dim(n_q);
        for _ in 0..DEPTH {
            trunk.push(Linear::init(n_in, HIDDEN, rng));
            n_in = HIDDEN;
        }
        let mean = Linear::init(HIDDEN, n_links, rng);
        let mut std = Linear::init(HIDDEN, n_links, rng);
        let inv = (initial_std_m.exp() - 1.0).ln();
        std.bias.iter_mut().for_each(|b| *b = inv);
        for w in std.weight.iter_mut() {
            *w *= 0.1;
        }
        Self { n_q, n_links, trunk, mean, std }
    }

    /// All layers in canonical order (trunk.0..3, mean, std).
    pub fn layers(&self) -> Vec<&Linear> {
        self.trunk.iter().chain([&self.mean, &self.std]).collect()
    }

    /// Mutable layers in canonical order.
    pub fn layers_mut(&mut self) -> Vec<&mut Linear> {
        let (trunk, mean, std) = (&mut self.trunk, &mut self.mean, &mut self.std);
        trunk.iter_mut().chain([mean, std]).collect()
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.layers().iter().map(|l| l.weight.len() + l.bias.len()).sum()
    }

    /// Zeroed gradients.
    pub fn zero_grads(&self) -> Grads {
        Grads { layers: self.layers().iter().map(|l| (vec![0.0; l.weight.len()], vec![0.0; l.bias.len()])).collect() }
    }

    /// Forward pass over `rows` encoded inputs (`[rows, input_dim]`); results in `cache`.
    pub fn forward(&self, input: &[f32], rows: usize, cache: &mut Cache, threads: usize) {
        assert_eq!(input.len(), rows * input_dim(self.n_q), "input size");
        cache.rows = rows;
        cache.input.clear();
        cache.input.extend_from_slice(input);
        cache.h.resize(DEPTH, Vec::new());
        for l in 0..DEPTH {
            let mut out = std::mem::take(&mut cache.h[l]);
            out.resize(rows * HIDDEN, 0.0);
            {
                let x: &[f32] = if l == 0 { &cache.input } else { &cache.h[l - 1] };
                self.trunk[l].forward(x, rows, &mut out, threads);
            }
            out.iter_mut().for_each(|v| *v = v.max(0.0));
            cache.h[l] = out;
        }
        let k = self.n_links;
        cache.mean.resize(rows * k, 0.0);
        cache.std_pre.resize(rows * k, 0.0);
        self.mean.forward(&cache.h[DEPTH - 1], rows, &mut cache.mean, threads);
        self.std.forward(&cache.h[DEPTH - 1], rows, &mut cache.std_pre, threads);
        cache.std.clear();
        cache.std.extend(cache.std_pre.iter().map(|&s| softplus(s) + STD_FLOOR_M));
    }

    /// Backward pass: given dL/dmean and dL/dstd (each `[rows, K]`) for the last forward pass in
    /// `cache`, accumulates parameter gradients into `grads`.
    pub fn backward(&self, cache: &Cache, d_mean: &[f32], d_std: &[f32], grads: &mut Grads, threads: usize) {
        let rows = cache.rows;
        let k = self.n_links;
        assert_eq!(d_mean.len(), rows * k);
        assert_eq!(d_std.len(), rows * k);
        let d_std_pre: Vec<f32> = d_std.iter().zip(&cache.std_pre).map(|(g, &s)| g * sigmoid(s)).collect();
        let h_last = &cache.h[DEPTH - 1];
        // Heads: dW = dYᵀ·H, db = Σ rows dY.
        for (li, dy) in [(DEPTH, d_mean), (DEPTH + 1, &d_std_pre[..])] {
            let (dw, db) = &mut grads.layers[li];
            matmul(dw, Mat::t(dy, rows, k), Mat::new(h_last, rows, HIDDEN), true, threads);
            for r in dy.chunks(k) {
                for (b, g) in db.iter_mut().zip(r) {
                    *b += g;
                }
            }
        }
        // dH = dMean·Wm + dStdPre·Ws.
        let mut dh = vec![0.0; rows * HIDDEN];
        matmul(&mut dh, Mat::new(d_mean, rows, k), Mat::new(&self.mean.weight, k, HIDDEN), false, threads);
        matmul(&mut dh, Mat::new(&d_std_pre, rows, k), Mat::new(&self.std.weight, k, HIDDEN), true, threads);
        let mut dx = Vec::new();
        for l in (0..DEPTH).rev() {
            // Through the ReLU: h > 0 ⇔ pre-activation > 0.
            for (g, &h) in dh.iter_mut().zip(&cache.h[l]) {
                if h <= 0.0 {
                    *g = 0.0;
                }
            }
            let (x, n_in): (&[f32], usize) =
                if l == 0 { (&cache.input, input_dim(self.n_q)) } else { (&cache.h[l - 1], HIDDEN) };
            let (dw, db) = &mut grads.layers[l];
            matmul(dw, Mat::t(&dh, rows, HIDDEN), Mat::new(x, rows, n_in), true, threads);
            for r in dh.chunks(HIDDEN) {
                for (b, g) in db.iter_mut().zip(r) {
                    *b += g;
                }
            }
            if l > 0 {
                dx.resize(rows * HIDDEN, 0.0);
                matmul(
                    &mut dx,
                    Mat::new(&dh, rows, HIDDEN),
                    Mat::new(&self.trunk[l].weight, HIDDEN, n_in),
                    false,
                    threads,
                );
                std::mem::swap(&mut dh, &mut dx);
            }
        }
    }

    /// Forward-mode Jacobian of the mean head with respect to q for the rows of the last forward
    /// pass: `out[(r·K + k)·n_q + i] = ∂μ_k/∂q_i` at row r. `q_rows` holds each row's q
    /// (`[rows, n_q]`), needed for the tangents of sin and cos in the encoding.
    pub fn mean_jacobian_q(&self, q_rows: &[f32], cache: &mut Cache, out: &mut [f32], threads: usize) {
        let rows = cache.rows;
        let (nq, k) = (self.n_q, self.n_links);
        let n_enc = nq + 3;
        let d_in = input_dim(nq);
        assert_eq!(q_rows.len(), rows * nq);
        assert_eq!(out.len(), rows * k * nq);
        let t_rows = rows * nq;
        // Layer 1 tangent: row (r, i) = W1[:, i] + cos(q_i)·W1[:, sin_i] − sin(q_i)·W1[:, cos_i].
        let w1 = &self.trunk[0].weight;
        let mut t = std::mem::take(&mut cache.tangent);
        t.resize(t_rows * HIDDEN, 0.0);
        for r in 0..rows {
            for i in 0..nq {
                let qi = q_rows[r * nq + i];
                let (s, c) = qi.sin_cos();
                let row = &mut t[(r * nq + i) * HIDDEN..(r * nq + i + 1) * HIDDEN];
                let h = &cache.h[0][r * HIDDEN..(r + 1) * HIDDEN];
                for (j, o) in row.iter_mut().enumerate() {
                    let w = &w1[j * d_in..(j + 1) * d_in];
                    let v = w[i] + c * w[n_enc + i] - s * w[2 * n_enc + i];
                    *o = if h[j] > 0.0 { v } else { 0.0 };
                }
            }
        }
        let mut t2 = std::mem::take(&mut cache.tangent2);
        t2.resize(t_rows * HIDDEN, 0.0);
        for l in 1..DEPTH {
            matmul(
                &mut t2,
                Mat::new(&t, t_rows, HIDDEN),
                Mat::t(&self.trunk[l].weight, HIDDEN, HIDDEN),
                false,
                threads,
            );
            for r in 0..rows {
                let h = &cache.h[l][r * HIDDEN..(r + 1) * HIDDEN];
                for i in 0..nq {
                    let row = &mut t2[(r * nq + i) * HIDDEN..(r * nq + i + 1) * HIDDEN];
                    for (o, &hv) in row.iter_mut().zip(h) {
                        if hv <= 0.0 {
                            *o = 0.0;
                        }
                    }
                }
            }
            std::mem::swap(&mut t, &mut t2);
        }
        // dμ = T·Wmᵀ: [(r, i), k] → out[(r, k), i].
        let mut dm = vec![0.0; t_rows * k];
        matmul(&mut dm, Mat::new(&t, t_rows, HIDDEN), Mat::t(&self.mean.weight, k, HIDDEN), false, threads);
        for r in 0..rows {
            for i in 0..nq {
                for kk in 0..k {
                    out[(r * k + kk) * nq + i] = dm[(r * nq + i) * k + kk];
                }
            }
        }
        cache.tangent = t;
        cache.tangent2 = t2;
    }
}

impl StochasticSdfNet {
    /// Reverse-mode gradients of single mean outputs for chosen (row, link) pairs of the last
    /// forward pass: for pair p = (r, k) at row r, `out[p·(n_q + 3) + i] = ∂μ_k/∂q_i` for
    /// i < n_q, then `out[p·(n_q + 3) + n_q + a] = ∂μ_k/∂x_a`. One backward pass per pair (three 256 × 256 products), against
    /// [`Self::mean_jacobian_q`]'s eight tangents per row for all K links: cheaper wherever a
    /// row needs fewer than ~8 links' gradients, and it gives ∇ₓμ — the direction in which the
    /// distance grows — exactly, at no extra cost. `q_rows` holds each row's q (`[rows, n_q]`)
    /// and `x_rows` each row's point, as encoded.
    pub fn mean_gradients_pairs(
        &self,
        q_rows: &[f32],
        x_rows: &[[f32; 3]],
        pairs: &[(usize, usize)],
        cache: &Cache,
        out: &mut [f32],
        threads: usize,
    ) {
        let rows = cache.rows;
        let (nq, k) = (self.n_q, self.n_links);
        let n_enc = nq + 3;
        let d_in = input_dim(nq);
        let np = pairs.len();
        assert_eq!(q_rows.len(), rows * nq);
        assert_eq!(x_rows.len(), rows);
        let w = nq + 3;
        assert_eq!(out.len(), np * w);
        if np == 0 {
            return;
        }
        // g = ∂μ_k/∂h_last, masked by the last ReLU.
        let last = DEPTH - 1;
        let mut g = vec![0.0f32; np * HIDDEN];
        for (p, &(r, kk)) in pairs.iter().enumerate() {
            assert!(r < rows && kk < k, "pair ({r}, {kk}) outside {rows} rows × {k} links");
            let w = &self.mean.weight[kk * HIDDEN..(kk + 1) * HIDDEN];
            let h = &cache.h[last][r * HIDDEN..(r + 1) * HIDDEN];
            for ((o, &wv), &hv) in g[p * HIDDEN..(p + 1) * HIDDEN].iter_mut().zip(w).zip(h) {
                *o = if hv > 0.0 { wv } else { 0.0 };
            }
        }
        let mut g2 = vec![0.0f32; np * HIDDEN];
        for l in (1..DEPTH).rev() {
            // ∂/∂h_{l−1} = g·W_l (W_l is [out, in]), masked by layer l−1's ReLU.
            matmul(&mut g2, Mat::new(&g, np, HIDDEN), Mat::new(&self.trunk[l].weight, HIDDEN, HIDDEN), false, threads);
            for (p, &(r, _)) in pairs.iter().enumerate() {
                let h = &cache.h[l - 1][r * HIDDEN..(r + 1) * HIDDEN];
                for (o, &hv) in g2[p * HIDDEN..(p + 1) * HIDDEN].iter_mut().zip(h) {
                    if hv <= 0.0 {
                        *o = 0.0;
                    }
                }
            }
            std::mem::swap(&mut g, &mut g2);
        }
        // ∂/∂input = g·W_1, then through the encoding [v, sin v, cos v] for v = (q, x).
        let mut gi = vec![0.0f32; np * d_in];
        matmul(&mut gi, Mat::new(&g, np, HIDDEN), Mat::new(&self.trunk[0].weight, HIDDEN, d_in), false, threads);
        for (p, &(r, _)) in pairs.iter().enumerate() {
            let gin = &gi[p * d_in..(p + 1) * d_in];
            let through = |i: usize, v: f32| {
                let (s, c) = v.sin_cos();
                gin[i] + c * gin[n_enc + i] - s * gin[2 * n_enc + i]
            };
            for i in 0..nq {
                out[p * w + i] = through(i, q_rows[r * nq + i]);
            }
            for a in 0..3 {
                out[p * w + nq + a] = through(nq + a, x_rows[r][a]);
            }
        }
    }
}

/// Adam (Kingma & Ba), PyTorch defaults β = (0.9, 0.999), ε = 1e-8.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// β₁.
    pub beta1: f32,
    /// β₂.
    pub beta2: f32,
    /// ε.
    pub eps: f32,
    /// Steps taken.
    pub step: u64,
    /// First moments, layout of [`Grads`].
    pub m: Grads,
    /// Second moments.
    pub v: Grads,
}

impl Adam {
    /// A new optimiser for `net`.
    pub fn new(net: &StochasticSdfNet, lr: f32) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, m: net.zero_grads(), v: net.zero_grads() }
    }

    /// One update with gradients `g` (already averaged over the batch).
    pub fn update(&mut self, net: &mut StochasticSdfNet, g: &Grads) {
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let step = self.lr / bc1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        for (li, layer) in net.layers_mut().into_iter().enumerate() {
            let (gw, gb) = &g.layers[li];
            let (mw, mb) = &mut self.m.layers[li];
            let (vw, vb) = &mut self.v.layers[li];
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

    fn net_and_inputs(rows: usize) -> (StochasticSdfNet, Vec<f32>, Vec<f32>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let net = StochasticSdfNet::new(2, 3, 0.05, &mut rng);
        let mut q_rows = Vec::new();
        let mut input = vec![0.0; rows * input_dim(2)];
        for r in 0..rows {
            let q = [rng.gen_range(-2.0..2.0f32), rng.gen_range(-2.0..2.0f32)];
            let x = [rng.gen_range(-1.0..1.0f32), rng.gen_range(-1.0..1.0f32), rng.gen_range(-1.0..1.0f32)];
            encode(&q, &x, &mut input[r * input_dim(2)..(r + 1) * input_dim(2)]);
            q_rows.extend_from_slice(&q);
        }
        (net, input, q_rows)
    }

    /// Loss used for the gradient check: Σ a·mean + b·std with fixed random a, b.
    fn probe_loss(net: &StochasticSdfNet, input: &[f32], rows: usize, a: &[f32], b: &[f32]) -> f64 {
        let mut c = Cache::default();
        net.forward(input, rows, &mut c, 1);
        c.mean.iter().zip(a).map(|(m, a)| (*m as f64) * (*a as f64)).sum::<f64>()
            + c.std.iter().zip(b).map(|(s, b)| (*s as f64) * (*b as f64)).sum::<f64>()
    }

    #[test]
    fn backward_matches_finite_differences() {
        let rows = 5;
        let (net, input, _) = net_and_inputs(rows);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let a: Vec<f32> = (0..rows * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..rows * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let mut c = Cache::default();
        net.forward(&input, rows, &mut c, 1);
        let mut g = net.zero_grads();
        net.backward(&c, &a, &b, &mut g, 1);
        let mut checked = 0;
        for li in 0..DEPTH + 2 {
            for (is_bias, n) in [(false, net.layers()[li].weight.len()), (true, net.layers()[li].bias.len())] {
                for idx in (0..n).step_by((n / 7).max(1)) {
                    let h = 1e-2f32;
                    let mut plus = net.clone();
                    let mut minus = net.clone();
                    let set = |m: &mut StochasticSdfNet, d: f32| {
                        let mut ls = m.layers_mut();
                        let l = &mut ls[li];
                        if is_bias {
                            l.bias[idx] += d;
                        } else {
                            l.weight[idx] += d;
                        }
                    };
                    set(&mut plus, h);
                    set(&mut minus, -h);
                    let fd = (probe_loss(&plus, &input, rows, &a, &b) - probe_loss(&minus, &input, rows, &a, &b))
                        / (2.0 * h as f64);
                    let an = if is_bias { g.layers[li].1[idx] } else { g.layers[li].0[idx] } as f64;
                    assert!(
                        (fd - an).abs() < 2e-3 * (1.0 + fd.abs()),
                        "layer {li} bias {is_bias} idx {idx}: fd {fd} an {an}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 50);
    }

    #[test]
    fn forward_jacobian_matches_finite_differences() {
        let rows = 6;
        let (net, input, q_rows) = net_and_inputs(rows);
        let mut c = Cache::default();
        net.forward(&input, rows, &mut c, 1);
        let mut jac = vec![0.0; rows * 3 * 2];
        net.mean_jacobian_q(&q_rows, &mut c, &mut jac, 1);
        let d = input_dim(2);
        for r in 0..rows {
            let x = [input[r * d + 2], input[r * d + 3], input[r * d + 4]];
            for i in 0..2 {
                let h = 1e-3f32;
                let eval = |dq: f32| {
                    let mut q = [q_rows[r * 2], q_rows[r * 2 + 1]];
                    q[i] += dq;
                    let mut e = vec![0.0; d];
                    encode(&q, &x, &mut e);
                    let mut c = Cache::default();
                    net.forward(&e, 1, &mut c, 1);
                    c.mean
                };
                let (p, m) = (eval(h), eval(-h));
                for k in 0..3 {
                    let fd = (p[k] - m[k]) / (2.0 * h);
                    let an = jac[(r * 3 + k) * 2 + i];
                    assert!((fd - an).abs() < 1e-3 * (1.0 + fd.abs()), "row {r} link {k} q{i}: fd {fd} an {an}");
                }
            }
        }
    }

    #[test]
    fn pair_gradients_match_finite_differences() {
        // Independent reference: central differences of the forward pass in q and in x.
        let rows = 5;
        let (mut net, input, q_rows) = net_and_inputs(rows);
        // A freshly initialised net has gradients of ~0.01: scaled up (the mean head is linear)
        // so that a relative error shows above the f32 differences' noise.
        net.mean.weight.iter_mut().for_each(|w| *w *= 30.0);
        let d = input_dim(2);
        let x_rows: Vec<[f32; 3]> = (0..rows).map(|r| [input[r * d + 2], input[r * d + 3], input[r * d + 4]]).collect();
        let mut c = Cache::default();
        net.forward(&input, rows, &mut c, 1);
        let pairs = [(0, 0), (0, 2), (3, 1), (4, 2), (1, 1), (3, 1)];
        let mut grads = vec![0.0; pairs.len() * 5];
        net.mean_gradients_pairs(&q_rows, &x_rows, &pairs, &c, &mut grads, 1);
        let mean_at = |q: [f32; 2], x: [f32; 3], k: usize| {
            let mut e = vec![0.0; d];
            encode(&q, &x, &mut e);
            let mut c = Cache::default();
            net.forward(&e, 1, &mut c, 1);
            c.mean[k]
        };
        // The network is piecewise linear: a one-sided difference that stays on one linear
        // piece is exact up to f32 rounding, one that crosses a kink is not. So for every
        // input the closest of the one-sided differences over three steps must match the
        // gradient to 0.5 % (a 2 % error in one block fails), and the gradients must not be
        // trivially small.
        let mut norm2 = 0.0f64;
        for (p, &(r, k)) in pairs.iter().enumerate() {
            let q0 = [q_rows[r * 2], q_rows[r * 2 + 1]];
            let at = mean_at(q0, x_rows[r], k);
            for i in 0..5 {
                let an = grads[p * 5 + i];
                let mut best = f32::INFINITY;
                for h in [1e-2f32, 3e-3, 1e-3] {
                    for sign in [1.0f32, -1.0] {
                        let (mut q, mut x) = (q0, x_rows[r]);
                        if i < 2 {
                            q[i] += sign * h;
                        } else {
                            x[i - 2] += sign * h;
                        }
                        let fd = sign * (mean_at(q, x, k) - at) / h;
                        best = best.min((fd - an).abs());
                    }
                }
                assert!(
                    best < 1e-4 + 5e-3 * an.abs(),
                    "pair {p} input {i}: gradient {an}, closest difference off by {best}"
                );
                norm2 += (an as f64).powi(2);
            }
        }
        assert!(norm2.sqrt() > 0.05, "gradients too small to test: {}", norm2.sqrt());
    }

    #[test]
    fn encode_rows_equals_encode_row_by_row() {
        // Runs of one configuration (the reused sines and cosines) and a change in between.
        let qa = [0.1f32, -0.7, 1.3, 2.9, -3.1, 0.0, 0.5, -1.5];
        let qb = [0.2f32, -0.6, 1.2, 2.8, -3.0, 0.1, 0.4, -1.4];
        let qs: Vec<&[f32]> = vec![&qa, &qa, &qa, &qb, &qb, &qa];
        let xs: Vec<[f32; 3]> = (0..qs.len()).map(|i| [0.1 * i as f32, -0.3, 1.1 - 0.2 * i as f32]).collect();
        let d = input_dim(8);
        let mut rows = vec![0.0f32; qs.len() * d];
        encode_rows(qs.len(), |i| qs[i], |i| xs[i], &mut rows);
        for i in 0..qs.len() {
            let mut one = vec![0.0f32; d];
            encode(qs[i], &xs[i], &mut one);
            assert_eq!(&rows[i * d..(i + 1) * d], &one[..], "row {i}");
        }
    }

    #[test]
    fn adam_minimises_a_quadratic_fit() {
        // Fit mean ≡ 0.3 and std ≡ 0.1 on random inputs: loss must fall by orders of magnitude.
        let rows = 64;
        let (mut net, input, _) = net_and_inputs(rows);
        let mut opt = Adam::new(&net, 1e-3);
        let mut c = Cache::default();
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..300 {
            net.forward(&input, rows, &mut c, 1);
            let dm: Vec<f32> = c.mean.iter().map(|m| 2.0 * (m - 0.3) / rows as f32).collect();
            let ds: Vec<f32> = c.std.iter().map(|s| 2.0 * (s - 0.1) / rows as f32).collect();
            last = c.mean.iter().map(|m| (m - 0.3).powi(2)).sum::<f32>()
                + c.std.iter().map(|s| (s - 0.1).powi(2)).sum::<f32>();
            first.get_or_insert(last);
            let mut g = net.zero_grads();
            net.backward(&c, &dm, &ds, &mut g, 1);
            opt.update(&mut net, &g);
        }
        assert!(last < 1e-3 * first.unwrap(), "first {first:?} last {last}");
    }
}
