//! Finishing a step, job by job: take the step's samples into the held ones, judge their age
//! and state (fault bits), run the law and judge its output (its health is measured: a
//! non-finite output is a fault, not a command), decide the mode and the dipole (with the
//! measure/actuate schedule), and build the answer's messages.

use super::{turn_with_body, Clock, ComputeTime, OpenStep, StepAnswer, StepCore};
use flight_core::mpc::RecoveryReason;
use flight_core::{Controller, Measurement, Output};
use protocol::{
    fault, ControllerKind, DipoleCommand, FlightHeartbeat, FlightMode, FlightStatus, Heartbeat,
    Message, MpcStatus, NodeState,
};

/// What the law made of a step's samples.
struct LawRun {
    /// The output as reported (a non-finite one with its floats zeroed).
    output: Output,
    /// Seconds the update took by the caller's clock (0 when the law did not run).
    update_s: f64,
    /// The law refused the sample.
    refused: bool,
    /// The law's output was not finite.
    non_finite: bool,
    /// The estimator's state after this step.
    estimate: Option<flight_core::estimator::Estimate>,
    /// The rates the law was given (bias-corrected with an estimator), when a gyro sample
    /// was held.
    rates_rad_s: Option<[f64; 3]>,
}

impl LawRun {
    /// The law gave a command.
    fn valid(&self) -> bool {
        !(self.refused || self.non_finite)
    }
}

/// Whether a sample taken at `sampled_at` is at most `max_age` old at `t`. A sample from
/// after `t` (a negative age) is no better than a stale one.
fn young_enough(t: f64, sampled_at: Option<f64>, max_age: f64) -> bool {
    sampled_at.is_some_and(|ts| (-1e-9..=max_age + 1e-9).contains(&(t - ts)))
}

/// Whether every real of `o` is finite (the command, the dummy input and the residual norm).
fn finite(o: &Output) -> bool {
    o.m_x_am2.is_finite() && o.v.is_finite() && o.f_norm.is_finite()
}

impl<C: Controller> StepCore<C> {
    /// Computes the answer of one step.
    pub(super) fn finish_step<K: Clock>(
        &mut self,
        step: OpenStep,
        clock: &K,
    ) -> StepAnswer<K::Stamp> {
        let started = clock.now();
        let t = step.sync.time_s;
        let measuring = self
            .settings
            .schedule
            .is_some_and(|s| s.measuring(self.cycle_pos));
        let mag_taken = self.take_samples(&step);
        let mut faults = self.sample_faults(t);
        // The MPC's gyro is lost but the magnetometer is not: the fallback law, if any, runs
        // (the fault bit still says the gyro is stale).
        let fallback = self.fallback.is_some()
            && faults & fault::MAG_STALE == 0
            && faults & fault::GYRO_STALE != 0;
        let stale = !fallback && faults & (fault::GYRO_STALE | fault::MAG_STALE) != 0;
        let run = if stale {
            LawRun {
                output: Output::ZERO,
                update_s: 0.0,
                refused: false,
                non_finite: false,
                estimate: None,
                rates_rad_s: None,
            }
        } else {
            self.run_law(&step, mag_taken, fallback, clock)
        };
        if !run.valid() {
            // No command from the law: say so rather than send a 0 as if it were one.
            faults |= fault::SENSOR_INVALID;
        }
        let valid = !stale && run.valid();
        let safe_change = (valid == self.safe).then_some(!valid);
        self.safe = !valid;
        if run.output.recovered {
            faults |= fault::SOLVER_RECOVERED;
        }
        let mode = self.mode(valid, self.law(fallback), &run.output);
        let m_x = self.command(valid, measuring, &run.output);
        let detumbled = self.declare_detumbled(t, valid, run.rates_rad_s);
        let mut a = StepAnswer {
            tick: step.sync.tick,
            t_s: t,
            last: step.sync.last,
            output: run.output,
            mode,
            faults,
            stale,
            refused: run.refused,
            non_finite: run.non_finite,
            safe_change,
            m_x_am2: m_x,
            measuring,
            update_s: run.update_s,
            started,
            estimate: run.estimate,
            detumbled,
            fallback,
            messages: [None; 4],
        };
        let compute_s = match self.settings.compute_time {
            ComputeTime::Off => 0.0,
            ComputeTime::Update => run.update_s,
            ComputeTime::Step => clock.seconds(started, clock.now()),
        };
        self.add_messages(&mut a, compute_s);
        a
    }

    /// Takes the step's samples into the held ones (a sample that is not fresh only when
    /// nothing is held). Returns whether a fresh magnetometer sample was taken.
    fn take_samples(&mut self, step: &OpenStep) -> bool {
        let t = step.sync.time_s;
        if let Some(g) = step.gyro {
            if g.fresh || self.last_gyro.is_none() {
                self.last_gyro = Some((t, g));
            }
        }
        // With a schedule, only a sample taken after a whole period with the torquer off.
        let mag_clean = self.settings.schedule.is_none() || self.prev_m_x == 0.0;
        let mut mag_taken = false;
        if let Some(m) = step.mag.filter(|_| mag_clean) {
            if m.fresh || self.last_mag.is_none() {
                self.last_mag = Some((t, m));
                mag_taken = m.fresh;
            }
        }
        mag_taken
    }

    /// The fault bits of the held samples at time `t`: stale (their ages), saturated, and
    /// frames rejected since the previous step.
    fn sample_faults(&mut self, t: f64) -> u8 {
        let max_age = self.settings.max_sample_age_s;
        let mut faults = 0u8;
        if self.settings.law == ControllerKind::Mpc
            && !young_enough(t, self.last_gyro.map(|x| x.0), max_age)
        {
            faults |= fault::GYRO_STALE;
        }
        // A schedule takes one clean sample per cycle: its age may grow by a cycle.
        let cycle_s = self.settings.schedule.map_or(0.0, |s| {
            s.cycle_periods as f64 * self.syncs.period().unwrap_or(0.0)
        });
        if !young_enough(t, self.last_mag.map(|x| x.0), max_age + cycle_s) {
            faults |= fault::MAG_STALE;
        }
        let sat = self
            .last_gyro
            .is_some_and(|g| g.1.saturated.iter().any(|&s| s))
            || self
                .last_mag
                .is_some_and(|m| m.1.saturated.iter().any(|&s| s));
        if sat {
            // Clipped values are still used (the sign is right), but reported.
            faults |= fault::SENSOR_INVALID;
        }
        if self.rejected_since_report {
            faults |= fault::FRAMES_REJECTED;
            self.rejected_since_report = false;
        }
        faults
    }

    /// Runs the law on the held samples (fresh ones present), or holds its last output
    /// (B-dot: until the next fresh magnetometer sample), and judges the output. With
    /// `fallback`, the MPC's gyro is lost: the fallback B-dot runs on the magnetometer, and the
    /// estimator is not stepped (it restarts after the gap, as after safe mode).
    fn run_law<K: Clock>(
        &mut self,
        step: &OpenStep,
        mag_taken: bool,
        fallback: bool,
        clock: &K,
    ) -> LawRun {
        let t = step.sync.time_s;
        let law = self.law(fallback);
        let schedule = self.settings.schedule;
        let measured = self.last_gyro.map(|g| g.1.rate_rad_s).filter(|_| !fallback);
        let mut b_body_t = self.last_mag.map(|m| m.1.field_t).unwrap_or([0.0; 3]);
        // The estimator takes the magnetometer only on the steps that took a valid sample. It
        // sits out a lost gyro, as in safe mode: propagated with a held rate, its magnetometer
        // updates would teach it a false bias; after the gap it starts afresh.
        let estimate = self
            .estimator
            .as_mut()
            .filter(|_| !fallback)
            .map(|e| e.step(t, measured, mag_taken.then_some(b_body_t)));
        let omega = match estimate {
            Some(e) => e.omega_rad_s,
            None => measured.unwrap_or([0.0; 3]),
        };
        if schedule.is_some() && law == ControllerKind::Mpc {
            let est = match self.field_estimate {
                Some((te, b)) if !mag_taken => turn_with_body(b, omega, t - te),
                _ => b_body_t,
            };
            self.field_estimate = Some((t, est));
            b_body_t = est;
        }
        let meas = Measurement {
            t_s: t,
            omega_rad_s: omega,
            b_body_t,
        };
        let bdot = law == ControllerKind::Bdot;
        let bdot_held = if schedule.is_some() {
            bdot && !mag_taken
        } else {
            bdot && step.mag.is_some_and(|m| !m.fresh)
        };
        let mut output = Output::ZERO;
        let mut update_s = 0.0;
        if !bdot_held {
            let from = clock.now();
            output = match self.fallback.as_mut() {
                Some(b) if fallback => b.update(&meas),
                _ => self.controller.update(&meas),
            };
            update_s = clock.seconds(from, clock.now());
            if bdot {
                self.held_output = output;
            }
        } else if schedule.is_some() {
            // The law runs once per clean sample; its command holds until the next.
            output = self.held_output;
        }
        let mut run = Self::judge(output, update_s);
        run.estimate = estimate;
        run.rates_rad_s = measured.map(|_| omega);
        run
    }

    /// The detumble decision of this step, on the rates the law was given: only on a step
    /// with a command, and a gyro sample no older than the MPC would use (B-dot runs without
    /// the gyro, so it may hold an old one).
    fn declare_detumbled(&mut self, t: f64, valid: bool, rates: Option<[f64; 3]>) -> bool {
        let max_age = self.settings.max_sample_age_s;
        let gyro_current = young_enough(t, self.last_gyro.map(|x| x.0), max_age);
        let rates = rates.filter(|_| valid && gyro_current);
        self.declare.step(&self.settings.declare, t, rates)
    }

    /// The health of the law's output: measured, not assumed. A non-finite real (m_x, v,
    /// ||F||) is a fault of the law: no command, its floats reported as 0 (they cannot be
    /// sent, and would vanish from a maximum), the trigger `non_finite`.
    fn judge(output: Output, update_s: f64) -> LawRun {
        if !finite(&output) {
            return LawRun {
                output: Output {
                    m_x_am2: 0.0,
                    v: 0.0,
                    f_norm: 0.0,
                    trigger: RecoveryReason::NonFinite.code(),
                    rejected: false,
                    ..output
                },
                update_s,
                refused: false,
                non_finite: true,
                estimate: None,
                rates_rad_s: None,
            };
        }
        LawRun {
            output,
            update_s,
            refused: output.rejected,
            non_finite: false,
            estimate: None,
            rates_rad_s: None,
        }
    }

    /// The law that runs this step: the fallback B-dot while the MPC's gyro is lost, else the
    /// configured one.
    fn law(&self, fallback: bool) -> ControllerKind {
        if fallback {
            ControllerKind::Bdot
        } else {
            self.settings.law
        }
    }

    /// The mode reported: safe without a command, else that of the law that ran.
    fn mode(&self, valid: bool, law: ControllerKind, output: &Output) -> FlightMode {
        if !valid {
            return FlightMode::Safe;
        }
        match (law, output.phase) {
            (ControllerKind::Mpc, 1) => FlightMode::MpcCondition1,
            (ControllerKind::Mpc, 2) => FlightMode::MpcCondition2,
            _ => FlightMode::Detumble,
        }
    }

    /// The dipole commanded (0 without a command and in a measure phase), and the schedule
    /// moved on by a step.
    fn command(&mut self, valid: bool, measuring: bool, output: &Output) -> f64 {
        let schedule = self.settings.schedule;
        let m_x = match schedule {
            _ if !valid => 0.0,
            None => output.m_x_am2,
            Some(_) if measuring => 0.0,
            // The law's limit is the torquer's times the duty: dividing restores the torquer's.
            Some(s) => {
                let limit = self.settings.m_max_am2;
                // f64::clamp's steps, without its panic on a bad limit (and its float
                // formatting, ~20 KB of firmware).
                let m = output.m_x_am2 / s.duty();
                if m < -limit {
                    -limit
                } else if m > limit {
                    limit
                } else {
                    m
                }
            }
        };
        self.prev_m_x = m_x;
        if let Some(s) = schedule {
            self.cycle_pos = (self.cycle_pos + 1) % s.cycle_periods;
        }
        m_x
    }

    /// The answer's messages in sending order: DipoleCommand, FlightStatus, MpcStatus (MPC),
    /// the heartbeat when due.
    fn add_messages<S>(&mut self, a: &mut StepAnswer<S>, compute_s: f64) {
        let law = self.settings.law;
        let counter = (a.tick & 0x0F) as u8;
        a.messages[0] = Some((
            Message::DipoleCommand(DipoleCommand {
                tick: a.tick,
                m_x_am2: a.m_x_am2,
                enable: a.mode != FlightMode::Safe,
                saturated: false,
            }),
            counter,
        ));
        a.messages[1] = Some((
            Message::FlightStatus(FlightStatus {
                tick: a.tick,
                mode: a.mode,
                controller: if a.fallback {
                    ControllerKind::Bdot
                } else {
                    law
                },
                faults: a.faults,
                compute_time_s: compute_s,
                compute_time_saturated: false,
                measuring: a.measuring,
                detumbled: a.detumbled,
            }),
            counter,
        ));
        if law == ControllerKind::Mpc && !a.fallback {
            a.messages[2] = Some((
                Message::MpcStatus(MpcStatus {
                    f_norm: a.output.f_norm as f32,
                    v_am2: a.output.v,
                    switched: a.output.switched,
                    recovered: a.output.recovered,
                    v_saturated: false,
                }),
                counter,
            ));
        }
        a.messages[3] = self.heartbeat(a.t_s, a.faults, a.tick);
    }

    /// The heartbeat, when one is due (each second of simulated time).
    fn heartbeat(&mut self, t: f64, faults: u8, tick: u16) -> Option<(Message, u8)> {
        if t + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = t + 1.0;
            let hb = Heartbeat {
                state: if self.safe {
                    NodeState::Safe
                } else {
                    NodeState::Running
                },
                faults,
                rejected: self.checker.counts().rejected().min(u16::MAX as u32) as u16,
                tick,
                version: protocol::PROTOCOL_VERSION,
            };
            let counter = self.hb_counter;
            self.hb_counter = (self.hb_counter + 1) & 0x0F;
            Some((Message::FlightHeartbeat(FlightHeartbeat(hb)), counter))
        } else {
            None
        }
    }
}
