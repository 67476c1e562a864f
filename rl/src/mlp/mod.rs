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

#[cfg(target_arch = "x86_64")]
mod avx512;
mod kernels;

use crate::adam::Adam;
use crate::{check_dim, RlError};
use kernels::{
    act_grad, col_sums, ensure_shape, layer_forward, lerp, mul_views, transpose_into, transposed,
    view,
};
use nalgebra::{DMatrix, DVector};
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
    /// Each layer's `Wᵀ`, copied so that `Wᵀ δ` reads contiguous columns.
    wt: Vec<DMatrix<f32>>,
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

/// Which gradients [`Mlp::backward_into`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wants {
    /// The parameters' (`dw`, `db`); `d_input` is left as it was.
    Params,
    /// `d_input` only.
    Input,
    Both,
}

/// Widest layer [`Mlp::forward_one`] handles on the stack; wider nets use [`OneScratch`].
pub const STACK_WIDTH: usize = 256;

/// Preallocated scratch for [`Mlp::forward_one_with`] (any width).
#[derive(Clone, Debug)]
pub struct OneScratch {
    a: Vec<f32>,
    b: Vec<f32>,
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
            layer_forward(out, &l.w, &prev[i], l.b.as_slice(), l.act);
        }
        Ok(())
    }

    /// Backprop of `d_out = dL/dy` (`n_out × B`) through the pass recorded in `cache`.
    pub fn backward(&self, cache: &ForwardCache, d_out: &DMatrix<f32>) -> Result<Grads, RlError> {
        let mut g = Grads::default();
        self.backward_into(cache, d_out, &mut g, Wants::Both)?;
        Ok(g)
    }

    /// Allocation-free backward (after the first call), of the gradients `wants` asks
    /// for: the critic's step and the actor's need the parameters' only (the input is
    /// the minibatch), the actor step needs only `d_input` from the critic (eq. 6).
    pub fn backward_into(
        &self,
        cache: &ForwardCache,
        d_out: &DMatrix<f32>,
        g: &mut Grads,
        wants: Wants,
    ) -> Result<(), RlError> {
        let param_grads = wants != Wants::Input;
        let n = self.layers.len();
        check_dim("forward cache layers", n + 1, cache.acts.len())?;
        let bsz = cache.acts[0].ncols();
        check_dim("d_out rows", self.output_dim(), d_out.nrows())?;
        check_dim("d_out cols", bsz, d_out.ncols())?;
        g.dw.resize_with(n, Default::default);
        g.db.resize_with(n, Default::default);
        g.delta.resize_with(n, Default::default);
        g.wt.resize_with(n, Default::default);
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
                let wt = &mut g.wt[i + 1];
                transpose_into(&self.layers[i + 1].w, wt);
                mul_views(delta, &view(wt), &view(&hi[0]));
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
                col_sums(delta.as_slice(), g.db[i].as_mut_slice());
            }
        }
        if wants != Wants::Params {
            ensure_shape(&mut g.d_input, self.input_dim(), bsz);
            transpose_into(&self.layers[0].w, &mut g.wt[0]);
            mul_views(&mut g.d_input, &view(&g.wt[0]), &view(&g.delta[0]));
        }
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
            lerp(t.w.as_mut_slice(), e.w.as_slice(), eps);
            lerp(t.b.as_mut_slice(), e.b.as_slice(), eps);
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
mod tests;
