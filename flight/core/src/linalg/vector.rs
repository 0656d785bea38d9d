//! Vector helpers on fixed arrays and slices (no alloc) in the MPC's scalar `R`.

use crate::Real;

/// Cross product `a x b`.
pub(crate) fn cross<R: Real>(a: &[R; 3], b: &[R; 3]) -> [R; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Partial sums of the inner products: element `e` goes to sum `e % LANES`.
const LANES: usize = 8;

/// The fixed reduction of the partial sums: a balanced tree.
#[inline(always)]
fn reduce<R: Real>(s: &[R; LANES]) -> R {
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
}

/// `y += a x` (when `a` is given), then the dot product of the (updated) `y` with `z(y, i)`,
/// element `e` into partial sum `e % LANES`, reduced by [`reduce`]. Eight independent chains
/// instead of one: the adds overlap (their latency, not the flops, bounds these short
/// vectors); the order is fixed, so host and MCU agree.
#[inline(always)]
fn fused<R: Real, const AXPY: bool>(y: &mut [R], a: R, x: &[R], z: impl Fn(&[R], usize) -> R) -> R {
    let n = y.len();
    assert!(!AXPY || x.len() == n);
    let mut s = [R::ZERO; LANES];
    let mut i = 0;
    while i + LANES <= n {
        for j in 0..LANES {
            if AXPY {
                y[i + j] += a * x[i + j];
            }
            s[j] += y[i + j] * z(y, i + j);
        }
        i += LANES;
    }
    for j in 0..n - i {
        if AXPY {
            y[i + j] += a * x[i + j];
        }
        s[j] += y[i + j] * z(y, i + j);
    }
    reduce(&s)
}

/// Dot product of equal-length slices (eight partial sums, see [`fused`]).
#[inline(always)]
pub(crate) fn dot<R: Real>(a: &[R], b: &[R]) -> R {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [R::ZERO; LANES];
    let mut i = 0;
    while i + LANES <= n {
        for j in 0..LANES {
            s[j] += a[i + j] * b[i + j];
        }
        i += LANES;
    }
    for j in 0..n - i {
        s[j] += a[i + j] * b[i + j];
    }
    reduce(&s)
}

/// `y += a x`, then [`dot`]`(y, z)` of the updated `y`, in one pass; exactly the same
/// operations in the same order as [`axpy`] followed by [`dot`] (the Gram-Schmidt loop of
/// GMRES fuses each projection with the next inner product).
#[inline(always)]
pub(crate) fn axpy_dot<R: Real>(y: &mut [R], a: R, x: &[R], z: &[R]) -> R {
    assert!(z.len() == y.len());
    fused::<R, true>(y, a, x, |_, e| z[e])
}

/// `y += a x`, then [`dot`]`(y, y)` of the updated `y`, in one pass (as [`axpy_dot`]).
#[inline(always)]
pub(crate) fn axpy_norm2<R: Real>(y: &mut [R], a: R, x: &[R]) -> R {
    fused::<R, true>(y, a, x, |y, e| y[e])
}

/// Euclidean norm of a slice.
#[inline(always)]
pub(crate) fn norm<R: Real>(a: &[R]) -> R {
    dot(a, a).sqrt()
}

/// `y += a * x`.
#[inline(always)]
pub(crate) fn axpy<R: Real>(y: &mut [R], a: R, x: &[R]) {
    for (yi, xi) in y.iter_mut().zip(x.iter()) {
        *yi += a * *xi;
    }
}
