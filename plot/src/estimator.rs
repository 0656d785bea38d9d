//! The on-board estimator against the truth: its gyro-bias estimate beside the plant's true
//! bias, and the angle between the true attitude and its estimate, from a run folder whose
//! `flight_status.csv` has the estimator's columns (`[flight.estimator]` on).
//!
//! Both quaternions turn body into ECI axes, scalar first: the plant's (`truth.csv` `qw..qz`,
//! `plant/src/attitude.rs`) and the MEKF's (`est_qw..est_qz`, `flight_core::estimator::mekf`,
//! whose `to_body` is `R(q)^T v`), so the error rotation is `q_true* (x) q_est`. The flight
//! software's body axes are its sensors' (misalignment in a realistic scenario), which the
//! error includes. The two logs have different rates (`truth.csv` every `log.interval_s`,
//! `flight_status.csv` every step): the error is taken at the truth's times that have a step
//! at the same time.

use crate::csv::{read_table, read_table_with_gaps};
use crate::{PlotError, STATUS_FILE, TRUTH_FILE};
use std::collections::HashMap;
use std::path::Path;

/// The estimator's columns of a run, and the truth they are judged against.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorData {
    /// Time of each step, s (`flight_status.csv` `t_s`).
    pub t_s: Vec<f64>,
    /// Bias estimate per axis, deg/s; NaN on a step where the filter did not run.
    pub bias_deg_s: [Vec<f64>; 3],
    /// One-sigma attitude uncertainty, deg (`est_att_sigma_deg`), if the column exists; NaN
    /// where the filter did not run.
    pub att_sigma_deg: Option<Vec<f64>>,
    /// The truth's times, s, and its gyro bias per axis, deg/s (`gyro_bias_*_deg_s`), if
    /// `truth.csv` has them.
    pub true_bias: Option<(Vec<f64>, [Vec<f64>; 3])>,
    /// Attitude error, truth vs estimate, as (time s, angle deg), at the truth's times with a
    /// running filter at the same time; empty without the quaternion columns.
    pub attitude_error_deg: Vec<(f64, f64)>,
}

/// Columns the bias estimate is read from (their presence says the estimator was on).
const BIAS: [&str; 3] = ["bias_x_deg_s", "bias_y_deg_s", "bias_z_deg_s"];
const EST_Q: [&str; 4] = ["est_qw", "est_qx", "est_qy", "est_qz"];
const TRUE_Q: [&str; 4] = ["qw", "qx", "qy", "qz"];
const TRUE_BIAS: [&str; 3] = [
    "gyro_bias_x_deg_s",
    "gyro_bias_y_deg_s",
    "gyro_bias_z_deg_s",
];

/// Key matching two logs' times: whole milliseconds. Both are the same simulated step times
/// (multiples of the control period) up to rounding, far below a millisecond.
fn time_key(t_s: f64) -> i64 {
    (t_s * 1e3).round() as i64
}

/// The rotation angle between unit quaternions `a` and `b` (either sign), deg.
pub fn angle_between_deg(a: [f64; 4], b: [f64; 4]) -> f64 {
    // The error rotation a* (x) b: its scalar part is the dot product; its vector part's
    // norm follows from the unit norms. atan2 keeps small angles accurate, where acos is not.
    let dot = a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>().abs();
    let n2 = |q: &[f64; 4]| q.iter().map(|x| x * x).sum::<f64>();
    let vec = (n2(&a) * n2(&b) - dot * dot).max(0.0).sqrt();
    (2.0 * vec.atan2(dot)).to_degrees()
}

/// The estimator's data of the run in `dir`: `None` when `flight_status.csv` is absent or has
/// no estimator columns (a run without `[flight.estimator]`).
pub fn load_estimator(dir: &Path) -> Result<Option<EstimatorData>, PlotError> {
    let spath = dir.join(STATUS_FILE);
    if !spath.is_file() {
        return Ok(None);
    }
    let mut wanted = vec!["t_s", "est_running", "est_att_sigma_deg"];
    wanted.extend(BIAS.iter().chain(&EST_Q));
    let mut s = read_table_with_gaps(&spath, &wanted)?;
    let (Some(x), Some(y), Some(z), Some(t_s)) = (
        s.take(BIAS[0]),
        s.take(BIAS[1]),
        s.take(BIAS[2]),
        s.take("t_s"),
    ) else {
        return Ok(None);
    };
    // A step whose filter does not run reports a zero bias: not an estimate, left out.
    let running = s.take("est_running");
    let off = |k: usize| running.as_ref().is_some_and(|r| r[k] != 1.0);
    let mask = |v: Vec<f64>| -> Vec<f64> {
        let it = v.into_iter().enumerate();
        it.map(|(k, x)| if off(k) { f64::NAN } else { x }).collect()
    };
    let bias_deg_s = [mask(x), mask(y), mask(z)];
    let att_sigma_deg = s.take("est_att_sigma_deg").map(mask);
    let est_q: Option<Vec<Vec<f64>>> = EST_Q.iter().map(|c| s.take(c).map(mask)).collect();

    let tpath = dir.join(TRUTH_FILE);
    let mut wanted = vec!["t_s"];
    wanted.extend(TRUE_Q.iter().chain(&TRUE_BIAS));
    let mut t = read_table(&tpath, &wanted)?;
    let truth_t = t.take("t_s").unwrap_or_default();
    let true_bias = match TRUE_BIAS.map(|c| t.take(c)) {
        [Some(x), Some(y), Some(z)] => Some((truth_t.clone(), [x, y, z])),
        _ => None,
    };
    let true_q: Option<Vec<Vec<f64>>> = TRUE_Q.iter().map(|c| t.take(c)).collect();
    let attitude_error_deg = match (est_q, true_q) {
        (Some(e), Some(q)) => attitude_error(&t_s, &e, &truth_t, &q),
        _ => Vec::new(),
    };
    Ok(Some(EstimatorData {
        t_s,
        bias_deg_s,
        att_sigma_deg,
        true_bias,
        attitude_error_deg,
    }))
}

/// The error at each truth time (`truth_t`, quaternion columns `true_q`) that has a step with
/// a finite estimate (`est_q`) at the same time (`status_t`). After a plant restart a time
/// can repeat: the later step is taken.
fn attitude_error(
    status_t: &[f64],
    est_q: &[Vec<f64>],
    truth_t: &[f64],
    true_q: &[Vec<f64>],
) -> Vec<(f64, f64)> {
    let at = |cols: &[Vec<f64>], k: usize| [cols[0][k], cols[1][k], cols[2][k], cols[3][k]];
    let steps: HashMap<i64, usize> = status_t
        .iter()
        .enumerate()
        .map(|(k, &t)| (time_key(t), k))
        .collect();
    let mut out = Vec::new();
    for (i, &t) in truth_t.iter().enumerate() {
        let Some(&k) = steps.get(&time_key(t)) else {
            continue;
        };
        let (q, e) = (at(true_q, i), at(est_q, k));
        if q.iter().chain(&e).all(|x| x.is_finite()) {
            out.push((t, angle_between_deg(q, e)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_of_known_rotations() {
        let id = [1.0, 0.0, 0.0, 0.0];
        let h = 0.5_f64.to_radians();
        let one_deg_z = [h.cos(), 0.0, 0.0, h.sin()];
        assert!((angle_between_deg(id, one_deg_z) - 1.0).abs() < 1e-9);
        // q and -q are the same attitude.
        let neg = one_deg_z.map(|x| -x);
        assert!((angle_between_deg(id, neg) - 1.0).abs() < 1e-9);
        assert!(angle_between_deg(one_deg_z, one_deg_z).abs() < 1e-6);
        let half_turn = [0.0, 1.0, 0.0, 0.0];
        assert!((angle_between_deg(id, half_turn) - 180.0).abs() < 1e-9);
    }

    #[test]
    fn error_only_where_both_logs_have_the_time() {
        let status_t = [0.0, 0.1, 0.2, 0.30000000000000004];
        let h = 0.5_f64.to_radians();
        let est = vec![
            vec![1.0, 1.0, f64::NAN, h.cos()],
            vec![0.0; 4],
            vec![0.0; 4],
            vec![0.0, 0.0, f64::NAN, h.sin()],
        ];
        let truth_t = [0.0, 0.2, 0.3, 1.0];
        let truth = vec![vec![1.0; 4], vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]];
        let e = attitude_error(&status_t, &est, &truth_t, &truth);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!(e[0], (0.0, 0.0));
        assert!((e[1].0 - 0.3).abs() < 1e-12 && (e[1].1 - 1.0).abs() < 1e-9);
    }
}
