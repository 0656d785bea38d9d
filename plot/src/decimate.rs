//! Reducing long series to a few points per pixel column without losing their extremes.

/// A (time, value) point.
type Pt = (f64, f64);

/// Keep, for each of `buckets` equal slices of `[t0, t1]`, the minimum and the maximum point
/// (in time order), so a line drawn through the result has the same envelope as the full
/// series. Points whose value is not finite are dropped. Series with at most `2 * buckets`
/// finite points are returned unchanged.
pub(crate) fn envelope(t: &[f64], y: &[f64], t0: f64, t1: f64, buckets: usize) -> Vec<(f64, f64)> {
    let pts = t
        .iter()
        .zip(y)
        .filter(|(t, y)| t.is_finite() && y.is_finite())
        .map(|(&t, &y)| (t, y));
    let n = t.len().min(y.len());
    let buckets = buckets.max(1);
    if n <= 2 * buckets || t1 <= t0 {
        return pts.collect();
    }
    let width = (t1 - t0) / buckets as f64;
    let mut out = Vec::with_capacity(2 * buckets + 2);
    // (bucket index, min point, max point)
    let mut cur: Option<(i64, Pt, Pt)> = None;
    let flush = |out: &mut Vec<Pt>, lo: Pt, hi: Pt| {
        if lo == hi {
            out.push(lo);
        } else if lo.0 <= hi.0 {
            out.push(lo);
            out.push(hi);
        } else {
            out.push(hi);
            out.push(lo);
        }
    };
    for p in pts {
        let b = ((p.0 - t0) / width).floor() as i64;
        match &mut cur {
            Some((cb, lo, hi)) if *cb == b => {
                if p.1 < lo.1 {
                    *lo = p;
                }
                if p.1 > hi.1 {
                    *hi = p;
                }
            }
            _ => {
                if let Some((_, lo, hi)) = cur.take() {
                    flush(&mut out, lo, hi);
                }
                cur = Some((b, p, p));
            }
        }
    }
    if let Some((_, lo, hi)) = cur {
        flush(&mut out, lo, hi);
    }
    out
}

/// Thin a sorted list of instants so that no two kept ones are closer than `min_gap`.
pub(crate) fn thin_instants(ts: &[f64], min_gap: f64) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for &t in ts {
        match out.last() {
            Some(&last) if t - last < min_gap => {}
            _ => out.push(t),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_keeps_extremes_and_bounds_size() {
        let n = 150_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
        let mut y: Vec<f64> = t.iter().map(|t| (t * 0.01).sin()).collect();
        y[77_777] = 50.0;
        y[12_345] = -50.0;
        y[100] = f64::NAN;
        let e = envelope(&t, &y, 0.0, t[n - 1], 1000);
        assert!(e.len() <= 2 * 1001, "{}", e.len());
        assert!(e.iter().any(|p| p.1 == 50.0));
        assert!(e.iter().any(|p| p.1 == -50.0));
        assert!(e.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!(e.iter().all(|p| p.1.is_finite()));
    }

    #[test]
    fn short_series_unchanged() {
        let t = [0.0, 1.0, 2.0];
        let y = [3.0, f64::INFINITY, 5.0];
        assert_eq!(envelope(&t, &y, 0.0, 2.0, 10), vec![(0.0, 3.0), (2.0, 5.0)]);
    }

    #[test]
    fn thin() {
        assert_eq!(
            thin_instants(&[0.0, 0.1, 1.0, 1.05, 3.0], 0.5),
            vec![0.0, 1.0, 3.0]
        );
    }
}
