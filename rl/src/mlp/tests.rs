//! Gradient checks and the passes' agreement, against finite differences.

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

/// The AVX-512 kernels and the portable path compute the same passes: wide
/// and narrow layers (a row tail, more than one 64-row block, a width-1
/// output), a batch that leaves a column tail, and the soft update.
#[test]
fn the_avx512_passes_agree_with_the_portable_ones() {
    if !crate::simd::enabled() {
        eprintln!("no avx512f here: both runs take the portable path");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for sizes in [[13usize, 60, 40, 1], [7, 70, 9, 3]] {
        let acts = [Activation::Relu, Activation::Tanh, Activation::Identity];
        let m = Mlp::new(&sizes, &acts, &mut rng).unwrap();
        let other = Mlp::new(&sizes, &acts, &mut rng).unwrap();
        let bsz = 37;
        let x = DMatrix::from_fn(sizes[0], bsz, |_, _| rng.random_range(-1.0..1.0f32));
        let d = DMatrix::from_fn(sizes[3], bsz, |_, _| rng.random_range(-1.0..1.0f32));
        let run = |portable: bool| {
            crate::simd::force_portable(portable);
            let mut cache = ForwardCache::default();
            m.forward(&x, &mut cache).unwrap();
            let g = m.backward(&cache, &d).unwrap();
            let mut t = other.clone();
            t.soft_update_from(&m, 0.01).unwrap();
            crate::simd::force_portable(false);
            let mut all = cache.output().as_slice().to_vec();
            all.extend(g.params_flat());
            all.extend(g.d_input.iter());
            all.extend(t.params_flat());
            all
        };
        let (wide, portable) = (run(false), run(true));
        assert_eq!(wide.len(), portable.len());
        let worst = wide
            .iter()
            .zip(&portable)
            .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{sizes:?}: largest difference {worst}");
    }
}

#[test]
fn the_vectorised_tanh_is_within_1e_6_of_libm_s() {
    let mut worst = (0.0f32, 0.0f32);
    for i in -200_000..=200_000 {
        let x = i as f32 * 1e-4;
        let e = (super::kernels::tanh_approx(x) - x.tanh()).abs();
        if e > worst.0 {
            worst = (e, x);
        }
    }
    assert!(
        worst.0 < 1e-6,
        "largest error {} at x = {}",
        worst.0,
        worst.1
    );
    for x in [50.0f32, -100.0, f32::MAX, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(super::kernels::tanh_approx(x), x.tanh(), "at {x}");
    }
    for x in [1e-30f32, -1e-8, 1e-4] {
        let rel = (super::kernels::tanh_approx(x) - x.tanh()).abs() / x.abs();
        assert!(rel < 1e-6, "relative error {rel} at {x}");
    }
    assert!(super::kernels::tanh_approx(f32::NAN).is_nan());
}
