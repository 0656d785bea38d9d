//! Unrestarted GMRES on vectors of `N` triples (the MPC's `UVec<N, R>`) in the scalar `R`,
//! matrix-free: the operator is a closure (the MPC's Jacobian-vector products of `F`, by
//! forward differences or the tangent sweep).

use super::vector::{axpy, axpy_dot, axpy_norm2, dot, norm};
use crate::Real;

/// A vector of `N` triples (the MPC's `UVec<N>`).
type Triples<R, const N: usize> = [[R; 3]; N];

/// Unrestarted GMRES with `iters <= K` Arnoldi steps (modified
/// Gram-Schmidt, Givens rotations). `x` holds the initial guess on entry and
/// the solution on exit. Returns (iterations, final residual estimate).
///
/// `#[inline]`: LLVM may inline it into its two callers (the continuation step and the
/// recovery's Newton loop) as it did when it shared their module and codegen unit.
#[inline]
pub(crate) fn gmres<R: Real, const N: usize, const K: usize>(
    mut apply: impl FnMut(&Triples<R, N>, &mut Triples<R, N>),
    b: &Triples<R, N>,
    x: &mut Triples<R, N>,
    basis: &mut [Triples<R, N>; K],
    iters: usize,
) -> (usize, R) {
    let mut ax = [[R::ZERO; 3]; N];
    apply(x, &mut ax);
    gmres_from(apply, b, &ax, x, basis, iters)
}

/// [`gmres`] with the operator applied to the initial guess already: `ax = A x` on entry
/// (the continuation step evaluates it together with the right-hand side).
///
/// Over 80 lines, on purpose: Arnoldi with modified Gram-Schmidt, the Givens rotations and
/// the back substitution share the Hessenberg matrix and the rotations in one frame, in the
/// order of the textbook GMRES (Saad, Iterative Methods for Sparse Linear Systems, 6.5) and
/// read against it; split, they would pass those arrays around for no gain, and the MCU's
/// instruction counts are measured on this shape.
#[inline]
pub(crate) fn gmres_from<R: Real, const N: usize, const K: usize>(
    mut apply: impl FnMut(&Triples<R, N>, &mut Triples<R, N>),
    b: &Triples<R, N>,
    ax: &Triples<R, N>,
    x: &mut Triples<R, N>,
    basis: &mut [Triples<R, N>; K],
    iters: usize,
) -> (usize, R) {
    let iters = iters.min(K);
    let mut r = *ax;
    for (ri, bi) in r.as_flattened_mut().iter_mut().zip(b.as_flattened()) {
        *ri = *bi - *ri;
    }
    let beta = norm(r.as_flattened());
    if !(beta.is_finite() && beta > R::ZERO) || iters == 0 {
        return (0, beta);
    }
    let mut rmat = [[R::ZERO; K]; K]; // rmat[col][row], upper triangular
    let mut cs = [R::ZERO; K];
    let mut sn = [R::ZERO; K];
    let mut g = [R::ZERO; K];
    let mut rdiag_inv = [R::ZERO; K];
    g[0] = beta;
    let inv = R::ONE / beta;
    for (bi, ri) in basis[0].as_flattened_mut().iter_mut().zip(r.as_flattened()) {
        *bi = *ri * inv;
    }
    let mut res = beta;
    let mut done = 0;
    let mut w = [[R::ZERO; 3]; N];
    for j in 0..iters {
        apply(&basis[j], &mut w);
        // Modified Gram-Schmidt: h_i = <w, v_i>, w -= h_i v_i for i = 0..=j, then |w|; each
        // projection fused with the next inner product (same arithmetic, fewer passes).
        let mut h = [R::ZERO; K];
        let mut hi = dot(w.as_flattened(), basis[0].as_flattened());
        let mut hn2 = R::ZERO;
        for i in 0..=j {
            h[i] = hi;
            let wf = w.as_flattened_mut();
            if i < j {
                hi = axpy_dot(
                    wf,
                    -h[i],
                    basis[i].as_flattened(),
                    basis[i + 1].as_flattened(),
                );
            } else {
                hn2 = axpy_norm2(wf, -h[i], basis[i].as_flattened());
            }
        }
        let hn = hn2.sqrt();
        if !hn.is_finite() || !h.iter().all(|v| v.is_finite()) {
            break;
        }
        for i in 0..j {
            let t = cs[i] * h[i] + sn[i] * h[i + 1];
            h[i + 1] = -sn[i] * h[i] + cs[i] * h[i + 1];
            h[i] = t;
        }
        // As the C++ peer: no overflow guard (h and hn are at most |w|, finite here).
        let d = (h[j] * h[j] + hn * hn).sqrt();
        if d == R::ZERO {
            break;
        }
        // One division: the rotation and the back substitution use 1/d (the diagonal of R).
        let rd = R::ONE / d;
        cs[j] = h[j] * rd;
        sn[j] = hn * rd;
        h[j] = d;
        rdiag_inv[j] = rd;
        let gj = g[j];
        g[j] = cs[j] * gj;
        let gn = -sn[j] * gj;
        if j + 1 < K {
            g[j + 1] = gn;
        }
        res = gn.abs();
        rmat[j] = h;
        done = j + 1;
        // Lucky breakdown: the Krylov space is invariant, solution exact.
        if hn <= R::BREAKDOWN * beta {
            break;
        }
        if j + 1 < iters {
            let inv = R::ONE / hn;
            for (bi, wi) in basis[j + 1]
                .as_flattened_mut()
                .iter_mut()
                .zip(w.as_flattened())
            {
                *bi = *wi * inv;
            }
        }
    }
    // Back substitution R y = g.
    let mut y = [R::ZERO; K];
    for i in (0..done).rev() {
        let mut s = g[i];
        for k in i + 1..done {
            s -= rmat[k][i] * y[k];
        }
        // rmat[i][i] = d > 0 (d == 0 stops before the column is stored).
        y[i] = s * rdiag_inv[i];
    }
    for i in 0..done {
        axpy(x.as_flattened_mut(), y[i], basis[i].as_flattened());
    }
    (done, res)
}
