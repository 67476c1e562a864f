//! Dense multilayer perceptron on nalgebra `f32` matrices with manual backprop.
//!
//! Layout: a batch is a matrix with **one column per sample** (`n_in × B`), so a layer is
//! `Y = f(W X + b)` with `W: n_out × n_in`. The batched path (training) goes through
//! nalgebra's `gemm`, which dispatches to `matrixmultiply::sgemm` and honours arbitrary
//! strides — that lets the weight gradient `δ Xᵀ` use a transposed *view* instead of a copy,
//! so a training step allocates nothing once the caches have their shape.
//! The single-sample path [`Mlp::forward_one`] is plain loops over column-major weights on
//! stack scratch: it is what the robot runs every 0.1 s tick.
//!
//! Parameter order (flat vector, checkpoints, [`crate::PolicyWeights`]): for each layer,
//! `W` column-major, then `b`.

use crate::adam::Adam;
use crate::{check_dim, RlError};
use nalgebra::{DMatrix, DMatrixView, DVector, Dyn};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Activation of one layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    Relu,
    Tanh,
    Identity,
}

impl Activation {
    #[inline(always)]
    pub fn apply(self, z: f32) -> f32 {
        match self {
            Activation::Relu => z.max(0.0),
            Activation::Tanh => z.tanh(),
            Activation::Identity => z,
        }
    }
    /// f'(z) written in terms of the output y = f(z): that is all the cache keeps.
    #[inline(always)]
    pub fn grad_from_output(self, y: f32) -> f32 {
        match self {
            Activation::Relu => {
                if y > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Tanh => 1.0 - y * y,
            Activation::Identity => 1.0,
        }
    }
    /// Stable wire code (used by the policy checksum).
    pub fn code(self) -> u8 {
        match self {
            Activation::Relu => 0,
            Activation::Tanh => 1,
            Activation::Identity => 2,
        }
    }
}

/// One dense layer `y = act(W x + b)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    pub w: DMatrix<f32>,
    pub b: DVector<f32>,
    pub act: Activation,
}

/// A multilayer perceptron.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    layers: Vec<Layer>,
}

/// Activations of a batched forward pass, kept for [`Mlp::backward`].
/// `acts[0]` is a copy of the input, `acts[i+1]` the output of layer `i`.
#[derive(Clone, Debug, Default)]
pub struct ForwardCache {
    pub acts: Vec<DMatrix<f32>>,
}

impl ForwardCache {
    /// Output of the last layer (`n_out × B`).
    pub fn output(&self) -> &DMatrix<f32> {
        &self.acts[self.acts.len() - 1]
    }
}

/// Gradients from [`Mlp::backward`]: parameters (same shapes as the layers) and the input.
#[derive(Clone, Debug, Default)]
pub struct Grads {
    pub dw: Vec<DMatrix<f32>>,
    pub db: Vec<DVector<f32>>,
    /// dL/dx, `n_in × B`: the actor update reads dQ/da from the critic's rows here.
    pub d_input: DMatrix<f32>,
    /// δ of each layer (pre-activation gradient), scratch kept to stay allocation-free.
    delta: Vec<DMatrix<f32>>,
}

impl Grads {
    /// Flattened parameter gradient in the order of [`Mlp::params_flat`].
    pub fn params_flat(&self) -> Vec<f32> {
        let mut v = Vec::new();
        for (w, b) in self.dw.iter().zip(&self.db) {
            v.extend_from_slice(w.as_slice());
            v.extend_from_slice(b.as_slice());
        }
        v
    }
}

/// Widest layer [`Mlp::forward_one`] handles on the stack; wider nets use [`OneScratch`].
pub const STACK_WIDTH: usize = 256;

/// Preallocated scratch for [`Mlp::forward_one_with`] (any width).
#[derive(Clone, Debug)]
pub struct OneScratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

#[inline]
fn ensure_shape(m: &mut DMatrix<f32>, r: usize, c: usize) {
    if m.shape() != (r, c) {
        *m = DMatrix::zeros(r, c);
    }
}

/// Transposed view of a column-major matrix (swapped strides, no copy): `gemm` hands the
/// strides to `matrixmultiply::sgemm`, so Aᵀ B costs the same as A B.
#[inline]
fn transposed(m: &DMatrix<f32>) -> DMatrixView<'_, f32, Dyn, Dyn> {
    let (r, c) = m.shape();
    DMatrixView::from_slice_with_strides(m.as_slice(), c, r, r, 1)
}

/// `out = a · b` for operands that may be strided views. Large products go to
/// `matrixmultiply` through nalgebra's `gemm`; when any dimension is ≤ 5 nalgebra falls back
/// to a column-slice path that mishandles non-unit row strides (debug UB check fires), so
/// those small products are done here with plain loops.
/// `z ← f(z + b)` column by column. The activation is matched once, outside
/// the loops, so each arm is a plain loop the compiler vectorises (a match per
/// element kept the batched forward scalar: 17 % of an update's time).
fn bias_act(z: &mut [f32], b: &[f32], act: Activation) {
    let rows = b.len();
    match act {
        Activation::Relu => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v = (*v + bi).max(0.0);
                }
            }
        }
        Activation::Tanh => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v = (*v + bi).tanh();
                }
            }
        }
        Activation::Identity => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v += bi;
                }
            }
        }
    }
}

/// `δ ← δ ⊙ f'(y)`, the activation matched once (see [`bias_act`]).
fn act_grad(delta: &mut [f32], y: &[f32], act: Activation) {
    match act {
        Activation::Relu => {
            for (d, &yv) in delta.iter_mut().zip(y) {
                *d = if yv > 0.0 { *d } else { 0.0 };
            }
        }
        Activation::Tanh => {
            for (d, &yv) in delta.iter_mut().zip(y) {
                *d *= 1.0 - yv * yv;
            }
        }
        Activation::Identity => {}
    }
}

/// Dot product with eight independent accumulators: a plain `.sum()` of f32
/// must add in order, which keeps it scalar; lanes let it vectorise.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f32 = ar.iter().zip(br).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

fn mul_views(
    out: &mut DMatrix<f32>,
    a: &DMatrixView<'_, f32, Dyn, Dyn>,
    b: &DMatrixView<'_, f32, Dyn, Dyn>,
) {
    const SMALL: usize = 5;
    let (m, k) = a.shape();
    let n = b.ncols();
    if m > SMALL && n > SMALL && k > SMALL {
        out.gemm(1.0, a, b, 0.0);
        return;
    }
    // Small products: index the underlying column-major storage directly so the inner
    // loop is contiguous (dot form when both operands are contiguous along k, axpy form
    // along the rows of `out` otherwise).
    let ((ars, acs), (brs, bcs)) = (a.strides(), b.strides());
    let (ad, bd) = (view_data(a), view_data(b));
    let o = out.as_mut_slice();
    if acs == 1 && brs == 1 {
        for j in 0..n {
            let bj = &bd[j * bcs..j * bcs + k];
            for i in 0..m {
                let ai = &ad[i * ars..i * ars + k];
                o[i + j * m] = dot(ai, bj);
            }
        }
    } else if m == 1 && bcs == 1 {
        // A row vector times a row-contiguous (transposed) matrix, e.g. dW of a
        // width-1 output layer: accumulate whole rows of b, contiguous.
        o.fill(0.0);
        for p in 0..k {
            let ap = ad[p * acs];
            let brow = &bd[p * brs..p * brs + n];
            for (oj, &bv) in o.iter_mut().zip(brow) {
                *oj += ap * bv;
            }
        }
    } else {
        o.fill(0.0);
        for j in 0..n {
            let oj = &mut o[j * m..(j + 1) * m];
            for p in 0..k {
                let bpj = bd[p * brs + j * bcs];
                if ars == 1 {
                    let acol = &ad[p * acs..p * acs + m];
                    for (oi, &ai) in oj.iter_mut().zip(acol) {
                        *oi += ai * bpj;
                    }
                } else {
                    for (i, oi) in oj.iter_mut().enumerate() {
                        *oi += ad[i * ars + p * acs] * bpj;
                    }
                }
            }
        }
    }
}

/// The storage slice a view indexes into (all elements reachable through its strides).
fn view_data<'a>(v: &DMatrixView<'a, f32, Dyn, Dyn>) -> &'a [f32] {
    let (r, c) = v.shape();
    let (rs, cs) = v.strides();
    let len = if r == 0 || c == 0 {
        0
    } else {
        (r - 1) * rs + (c - 1) * cs + 1
    };
    // SAFETY: the view was built by `view`/`transposed` from a whole matrix slice, and
    // `len` is exactly the extent its strides address, so this is in bounds and borrowed
    // for the view's lifetime.
    unsafe { std::slice::from_raw_parts(v.as_ptr(), len) }
}

/// Plain (unit row stride) view of a matrix, to pair with [`transposed`] in [`mul_views`].
#[inline]
fn view(m: &DMatrix<f32>) -> DMatrixView<'_, f32, Dyn, Dyn> {
    let (r, c) = m.shape();
    DMatrixView::from_slice_with_strides(m.as_slice(), r, c, 1, r)
}

impl Mlp {
    /// Random init: He-uniform (limit √(6/fan_in)) before ReLU because it keeps the
    /// activation variance constant through rectifiers; Glorot-uniform
    /// (limit √(6/(fan_in+fan_out))) before Tanh/Identity. Biases start at 0.
    pub fn new<R: Rng + ?Sized>(
        sizes: &[usize],
        acts: &[Activation],
        rng: &mut R,
    ) -> Result<Self, RlError> {
        let mut m = Self::zeros(sizes, acts)?;
        for l in &mut m.layers {
            let (fan_out, fan_in) = l.w.shape();
            let limit = match l.act {
                Activation::Relu => (6.0 / fan_in as f32).sqrt(),
                _ => (6.0 / (fan_in + fan_out) as f32).sqrt(),
            };
            for w in l.w.iter_mut() {
                *w = rng.random_range(-limit..limit);
            }
        }
        Ok(m)
    }

    /// Redraws the output layer's weights and biases from U(−limit, limit).
    pub fn init_output_layer_uniform<R: Rng + ?Sized>(&mut self, limit: f32, rng: &mut R) {
        if let Some(l) = self.layers.last_mut() {
            let limit = limit.abs().max(f32::MIN_POSITIVE);
            for w in l.w.iter_mut().chain(l.b.iter_mut()) {
                *w = rng.random_range(-limit..limit);
            }
        }
    }

    /// All-zero network of the given shape (`sizes` = [n_in, h1, ..., n_out]).
    pub fn zeros(sizes: &[usize], acts: &[Activation]) -> Result<Self, RlError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(RlError::Config(format!(
                "layer sizes {sizes:?}: need ≥ 2 non-zero sizes"
            )));
        }
        check_dim("activations per layer", sizes.len() - 1, acts.len())?;
        let layers = sizes
            .windows(2)
            .zip(acts)
            .map(|(io, &act)| Layer {
                w: DMatrix::zeros(io[1], io[0]),
                b: DVector::zeros(io[1]),
                act,
            })
            .collect();
        Ok(Self { layers })
    }

    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    pub fn input_dim(&self) -> usize {
        self.layers[0].w.ncols()
    }
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].w.nrows()
    }
    pub fn layer_sizes(&self) -> Vec<usize> {
        let mut s = vec![self.input_dim()];
        s.extend(self.layers.iter().map(|l| l.w.nrows()));
        s
    }
    pub fn activations(&self) -> Vec<Activation> {
        self.layers.iter().map(|l| l.act).collect()
    }
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(|l| l.w.len() + l.b.len()).sum()
    }

    /// Batched forward of `x` (`n_in × B`, one column per sample); result in `cache.output()`.
    pub fn forward(&self, x: &DMatrix<f32>, cache: &mut ForwardCache) -> Result<(), RlError> {
        check_dim("mlp input rows", self.input_dim(), x.nrows())?;
        let bsz = x.ncols();
        cache
            .acts
            .resize_with(self.layers.len() + 1, Default::default);
        ensure_shape(&mut cache.acts[0], x.nrows(), bsz);
        cache.acts[0].copy_from(x);
        for (i, l) in self.layers.iter().enumerate() {
            let (prev, rest) = cache.acts.split_at_mut(i + 1);
            let out = &mut rest[0];
            ensure_shape(out, l.w.nrows(), bsz);
            // Through `mul_views`: nalgebra's own loop for an output layer of
            // width 1 is scalar (20 % of an update's time before this).
            mul_views(out, &view(&l.w), &view(&prev[i]));
            bias_act(out.as_mut_slice(), l.b.as_slice(), l.act);
        }
        Ok(())
    }

    /// Backprop of `d_out = dL/dy` (`n_out × B`) through the pass recorded in `cache`.
    pub fn backward(&self, cache: &ForwardCache, d_out: &DMatrix<f32>) -> Result<Grads, RlError> {
        let mut g = Grads::default();
        self.backward_into(cache, d_out, &mut g, true)?;
        Ok(g)
    }

    /// Allocation-free backward (after the first call). With `param_grads = false` only
    /// `d_input` is computed — what the actor step needs from the critic (eq. 6).
    pub fn backward_into(
        &self,
        cache: &ForwardCache,
        d_out: &DMatrix<f32>,
        g: &mut Grads,
        param_grads: bool,
    ) -> Result<(), RlError> {
        let n = self.layers.len();
        check_dim("forward cache layers", n + 1, cache.acts.len())?;
        let bsz = cache.acts[0].ncols();
        check_dim("d_out rows", self.output_dim(), d_out.nrows())?;
        check_dim("d_out cols", bsz, d_out.ncols())?;
        g.dw.resize_with(n, Default::default);
        g.db.resize_with(n, Default::default);
        g.delta.resize_with(n, Default::default);
        for i in (0..n).rev() {
            let l = &self.layers[i];
            let (n_out, n_in) = l.w.shape();
            let y = &cache.acts[i + 1];
            // δ_i = (dL/dy_i) ⊙ f'(y_i); dL/dy_i is d_out for the last layer, W_{i+1}ᵀ δ_{i+1} otherwise.
            let (lo, hi) = g.delta.split_at_mut(i + 1);
            let delta = &mut lo[i];
            ensure_shape(delta, n_out, bsz);
            if i + 1 == n {
                delta.copy_from(d_out);
            } else {
                mul_views(delta, &transposed(&self.layers[i + 1].w), &view(&hi[0]));
            }
            act_grad(delta.as_mut_slice(), y.as_slice(), l.act);
            if param_grads {
                // dW = δ Xᵀ through a strided transposed view (no copy); db = Σ_batch δ.
                let x = &cache.acts[i];
                let xt = transposed(x);
                ensure_shape(&mut g.dw[i], n_out, n_in);
                mul_views(&mut g.dw[i], &view(delta), &xt);
                if g.db[i].len() != n_out {
                    g.db[i] = DVector::zeros(n_out);
                }
                let db = g.db[i].as_mut_slice();
                db.fill(0.0);
                for col in delta.as_slice().chunks_exact(n_out) {
                    for (s, &d) in db.iter_mut().zip(col) {
                        *s += d;
                    }
                }
            }
        }
        ensure_shape(&mut g.d_input, self.input_dim(), bsz);
        mul_views(
            &mut g.d_input,
            &transposed(&self.layers[0].w),
            &view(&g.delta[0]),
        );
        Ok(())
    }

    /// Scratch for [`Mlp::forward_one_with`], sized for this network.
    pub fn one_scratch(&self) -> OneScratch {
        let w = self.layers.iter().map(|l| l.w.nrows()).max().unwrap_or(0);
        OneScratch {
            a: vec![0.0; w],
            b: vec![0.0; w],
        }
    }

    /// Single-sample forward, zero allocation: stack scratch for widths ≤ [`STACK_WIDTH`]
    /// (the paper's 40/60 nets), otherwise one call to [`Mlp::one_scratch`] per call —
    /// use [`Mlp::forward_one_with`] to keep wide nets allocation-free.
    pub fn forward_one(&self, x: &[f32], out: &mut [f32]) -> Result<(), RlError> {
        if self.layers.iter().all(|l| l.w.nrows() <= STACK_WIDTH) {
            let mut a = [0.0f32; STACK_WIDTH];
            let mut b = [0.0f32; STACK_WIDTH];
            self.forward_one_impl(x, out, &mut a, &mut b)
        } else {
            let mut s = self.one_scratch();
            self.forward_one_with(x, out, &mut s)
        }
    }

    /// Single-sample forward with caller-owned scratch (allocation-free for any width).
    pub fn forward_one_with(
        &self,
        x: &[f32],
        out: &mut [f32],
        s: &mut OneScratch,
    ) -> Result<(), RlError> {
        let w = self.layers.iter().map(|l| l.w.nrows()).max().unwrap_or(0);
        if s.a.len() < w || s.b.len() < w {
            *s = self.one_scratch();
        }
        self.forward_one_impl(x, out, &mut s.a, &mut s.b)
    }

    fn forward_one_impl(
        &self,
        x: &[f32],
        out: &mut [f32],
        a: &mut [f32],
        b: &mut [f32],
    ) -> Result<(), RlError> {
        check_dim("forward_one input", self.input_dim(), x.len())?;
        check_dim("forward_one output", self.output_dim(), out.len())?;
        let n = self.layers.len();
        let (mut cur, mut nxt) = (a, b);
        for (i, l) in self.layers.iter().enumerate() {
            let (n_out, n_in) = l.w.shape();
            let input: &[f32] = if i == 0 { x } else { &cur[..n_in] };
            let y = &mut nxt[..n_out];
            y.copy_from_slice(l.b.as_slice());
            // Column-major W: y += W[:, j] · x_j is a contiguous axpy the compiler vectorises.
            for (col, &xj) in l.w.as_slice().chunks_exact(n_out).zip(input) {
                for (yi, &wij) in y.iter_mut().zip(col) {
                    *yi += wij * xj;
                }
            }
            for yi in y.iter_mut() {
                *yi = l.act.apply(*yi);
            }
            if i + 1 == n {
                out.copy_from_slice(y);
            }
            std::mem::swap(&mut cur, &mut nxt);
        }
        Ok(())
    }

    /// All parameters, layer by layer: `W` column-major then `b`.
    pub fn params_flat(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.num_params());
        for l in &self.layers {
            v.extend_from_slice(l.w.as_slice());
            v.extend_from_slice(l.b.as_slice());
        }
        v
    }

    /// Inverse of [`Mlp::params_flat`].
    pub fn set_params_flat(&mut self, p: &[f32]) -> Result<(), RlError> {
        check_dim("flat parameter vector", self.num_params(), p.len())?;
        if p.iter().any(|x| !x.is_finite()) {
            return Err(RlError::NonFinite("flat parameter vector"));
        }
        let mut o = 0;
        for l in &mut self.layers {
            for s in [l.w.as_mut_slice(), l.b.as_mut_slice()] {
                s.copy_from_slice(&p[o..o + s.len()]);
                o += s.len();
            }
        }
        Ok(())
    }

    fn same_shape(&self, other: &Mlp) -> Result<(), RlError> {
        check_dim("layer count", self.layers.len(), other.layers.len())?;
        for (a, b) in self.layers.iter().zip(&other.layers) {
            check_dim("layer rows", a.w.nrows(), b.w.nrows())?;
            check_dim("layer cols", a.w.ncols(), b.w.ncols())?;
        }
        Ok(())
    }

    /// Eq. 7: θ' ← (1 − ε) θ' + ε θ, with `self` the target θ' and `other` the eval net θ.
    pub fn soft_update_from(&mut self, other: &Mlp, eps: f32) -> Result<(), RlError> {
        self.same_shape(other)?;
        for (t, e) in self.layers.iter_mut().zip(&other.layers) {
            for (tp, &ep) in
                t.w.iter_mut()
                    .zip(e.w.iter())
                    .chain(t.b.iter_mut().zip(e.b.iter()))
            {
                *tp = (1.0 - eps) * *tp + eps * ep;
            }
        }
        Ok(())
    }

    /// One Adam step on every parameter from `g` (flat order), allocation-free.
    pub fn adam_step(&mut self, adam: &mut Adam, g: &Grads) -> Result<(), RlError> {
        check_dim("adam state size", self.num_params(), adam.len())?;
        check_dim("grad layers", self.layers.len(), g.dw.len())?;
        adam.begin_step();
        let mut o = 0;
        for (l, (dw, db)) in self.layers.iter_mut().zip(g.dw.iter().zip(&g.db)) {
            check_dim("grad dw", l.w.len(), dw.len())?;
            check_dim("grad db", l.b.len(), db.len())?;
            adam.update_segment(o, l.w.as_mut_slice(), dw.as_slice());
            o += l.w.len();
            adam.update_segment(o, l.b.as_mut_slice(), db.as_slice());
            o += l.b.len();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// L = Σ_ij c_ij y_ij, accumulated in f64 so the finite difference is not drowned in
    /// f32 summation error.
    fn loss(m: &Mlp, x: &DMatrix<f32>, c: &DMatrix<f32>) -> f64 {
        let mut cache = ForwardCache::default();
        m.forward(x, &mut cache).unwrap();
        cache
            .output()
            .iter()
            .zip(c.iter())
            .map(|(&y, &ci)| y as f64 * ci as f64)
            .sum()
    }

    fn rel_err(a: f64, n: f64) -> f64 {
        (a - n).abs() / (a.abs() + n.abs()).max(1e-2)
    }

    fn grad_check(acts: &[Activation], seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sizes = [4, 7, 6, 3];
        let mut m = Mlp::new(&sizes, acts, &mut rng).unwrap();
        // Non-zero biases so ReLU units sit away from their kink in general.
        let mut p = m.params_flat();
        for v in p.iter_mut() {
            *v += rng.random_range(-0.1..0.1);
        }
        m.set_params_flat(&p).unwrap();
        let bsz = 5;
        let x = DMatrix::from_fn(4, bsz, |_, _| rng.random_range(-1.0..1.0f32));
        let c = DMatrix::from_fn(3, bsz, |_, _| rng.random_range(-1.0..1.0f32));
        let mut cache = ForwardCache::default();
        m.forward(&x, &mut cache).unwrap();
        let g = m.backward(&cache, &c).unwrap();
        let ga = g.params_flat();
        let h = 1e-3f32;
        let mut worst = 0.0f64;
        for i in 0..p.len() {
            let mut q = p.clone();
            q[i] = p[i] + h;
            m.set_params_flat(&q).unwrap();
            let lp = loss(&m, &x, &c);
            q[i] = p[i] - h;
            m.set_params_flat(&q).unwrap();
            let lm = loss(&m, &x, &c);
            let num = (lp - lm) / (2.0 * h as f64);
            worst = worst.max(rel_err(ga[i] as f64, num));
        }
        m.set_params_flat(&p).unwrap();
        assert!(worst < 1e-2, "{acts:?}: param grad rel err {worst}");
        let mut worst_x = 0.0f64;
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            let num = (loss(&m, &xp, &c) - loss(&m, &xm, &c)) / (2.0 * h as f64);
            worst_x = worst_x.max(rel_err(g.d_input[i] as f64, num));
        }
        assert!(worst_x < 1e-2, "{acts:?}: input grad rel err {worst_x}");
    }

    #[test]
    fn gradient_check_every_activation() {
        use Activation::*;
        for (k, act) in [Relu, Tanh, Identity].into_iter().enumerate() {
            grad_check(&[act, act, act], 10 + k as u64);
        }
        // The DDPG shapes: ReLU hidden with tanh (actor) / linear (critic) heads.
        grad_check(&[Relu, Relu, Tanh], 20);
        grad_check(&[Relu, Relu, Identity], 21);
        grad_check(&[Tanh, Relu, Identity], 22);
    }

    #[test]
    fn forward_one_matches_batched_forward() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        use Activation::*;
        let m = Mlp::new(&[6, 40, 40, 2], &[Relu, Relu, Tanh], &mut rng).unwrap();
        let x = DMatrix::from_fn(6, 4, |_, _| rng.random_range(-2.0..2.0f32));
        let mut cache = ForwardCache::default();
        m.forward(&x, &mut cache).unwrap();
        let mut s = m.one_scratch();
        for j in 0..4 {
            let xs: Vec<f32> = x.column(j).iter().copied().collect();
            let (mut out, mut out2) = ([0.0f32; 2], [0.0f32; 2]);
            m.forward_one(&xs, &mut out).unwrap();
            m.forward_one_with(&xs, &mut out2, &mut s).unwrap();
            for i in 0..2 {
                assert!((out[i] - cache.output()[(i, j)]).abs() < 1e-5);
                assert_eq!(out[i], out2[i]);
            }
        }
        let mut out = [0.0f32; 2];
        assert!(m.forward_one(&[0.0; 5], &mut out).is_err());
        assert!(m.forward_one(&[0.0; 6], &mut [0.0; 3]).is_err());
    }

    #[test]
    fn soft_update_is_eq7() {
        use Activation::*;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let e = Mlp::new(&[2, 3, 1], &[Relu, Identity], &mut rng).unwrap();
        let mut t = Mlp::new(&[2, 3, 1], &[Relu, Identity], &mut rng).unwrap();
        let (pe, pt) = (e.params_flat(), t.params_flat());
        t.soft_update_from(&e, 0.007).unwrap();
        for ((n, o), ev) in t.params_flat().iter().zip(&pt).zip(&pe) {
            assert!((n - (0.993 * o + 0.007 * ev)).abs() < 1e-7);
        }
        t.soft_update_from(&e, 1.0).unwrap();
        assert_eq!(t.params_flat(), pe);
        let other = Mlp::new(&[2, 4, 1], &[Relu, Identity], &mut rng).unwrap();
        assert!(t.soft_update_from(&other, 0.5).is_err());
    }

    #[test]
    fn params_flat_roundtrip_and_rejects_bad_input() {
        use Activation::*;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut m = Mlp::new(&[3, 4, 2], &[Tanh, Identity], &mut rng).unwrap();
        assert_eq!(m.num_params(), 3 * 4 + 4 + 4 * 2 + 2);
        let p: Vec<f32> = (0..m.num_params()).map(|i| i as f32).collect();
        m.set_params_flat(&p).unwrap();
        assert_eq!(m.params_flat(), p);
        assert_eq!(m.layers()[0].w[(1, 0)], 1.0); // column-major
        assert!(m.set_params_flat(&p[1..]).is_err());
        let mut bad = p.clone();
        bad[0] = f32::INFINITY;
        assert!(m.set_params_flat(&bad).is_err());
        assert!(Mlp::zeros(&[3], &[]).is_err());
        assert!(Mlp::zeros(&[3, 2], &[Relu, Relu]).is_err());
    }
}
