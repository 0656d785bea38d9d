//! The sensor side of a step: the gyro and magnetometer samples, with the scenario's sensor
//! faults applied to what the sensors report, sent after the step's Sync.

use super::{PlantError, PlantNode};
use crate::quantise::quantise3;
use bus::CanBus;
use protocol::{Gyro, Mag, Message, Sync};

/// One sensor's reading as the faults see it: the values and their per-axis saturated flags.
pub(super) type Reading = ([f64; 3], [bool; 3]);

/// Stuck (hold the reading at the window's start, flags included), spikes and bias steps.
/// What a spike or bias step drives past the sensor's `range` is clipped and flagged saturated
/// exactly as the sensor model does ([`quantise3`]), so the flight software's invalid-sample
/// path sees it; the result is quantised as the protocol encodes it.
fn apply_sensor_fault(
    f: &crate::faults::SensorFaults,
    (t, dt): (f64, f64),
    reading: (&mut [f64; 3], &mut [bool; 3]),
    stuck: &mut Option<Reading>,
    (range, lsb): (f64, f64),
) {
    let (v, sat) = reading;
    if f.stuck(t) {
        (*v, *sat) = *stuck.get_or_insert((*v, *sat));
    } else {
        *stuck = None;
    }
    let o = f.offset(t, dt);
    if o != [0.0; 3] {
        let (q, over) = quantise3([v[0] + o[0], v[1] + o[1], v[2] + o[2]], range, lsb);
        *v = q;
        for (s, o) in sat.iter_mut().zip(over) {
            // A reading the sensor already flagged stays flagged.
            *s |= o;
        }
    }
}

impl PlantNode {
    /// Samples the sensors for step `tick` (`last`: the run's last step), applies the sensor
    /// faults and sends Sync, then the samples of the sensors that are alive. `scheduled`:
    /// when the Sync was due (real time), for its lateness.
    pub(super) async fn publish<B: CanBus>(
        &mut self,
        bus: &mut B,
        tick: u16,
        last: bool,
        scheduled: Option<std::time::Instant>,
    ) -> Result<(), PlantError> {
        let t = self.sim.time_s();
        let dt = self.sim.scenario().sim.control_period_s;
        let mut g = self.sim.sample_gyro();
        let mut m = self.sim.sample_mag();
        // Borrowed, not cloned: `self.sim` and the stuck values are separate fields.
        let sc = self.sim.scenario();
        let f = &sc.faults;
        // Sensor faults act on what the sensor reports, before it is encoded.
        apply_sensor_fault(
            &f.gyro,
            (t, dt),
            (&mut g.rate_rad_s, &mut g.saturated),
            &mut self.stuck_gyro,
            (sc.gyro.range_rad_s, protocol::scale::RATE_LSB_RAD_S),
        );
        apply_sensor_fault(
            &f.magnetometer,
            (t, dt),
            (&mut m.field_t, &mut m.saturated),
            &mut self.stuck_mag,
            (sc.magnetometer.range_t, protocol::scale::FIELD_LSB_T),
        );
        let (gyro_on, mag_on) = (!f.gyro.dead(t), !f.magnetometer.dead(t));
        let counter = (tick & 0x0F) as u8;
        let sync = Sync {
            tick,
            time_s: t,
            gyro_follows: gyro_on,
            mag_follows: mag_on,
            last,
        };
        let gyro = Message::Gyro(Gyro {
            rate_rad_s: g.rate_rad_s,
            saturated: g.saturated,
            fresh: g.fresh,
        });
        let mag = Message::Mag(Mag {
            field_t: m.field_t,
            saturated: m.saturated,
            fresh: m.fresh,
        });
        // Sync first, then the step's samples of the sensors that are alive.
        self.report.timing.sync_sent(scheduled);
        for (msg, on) in [(Message::Sync(sync), true), (gyro, gyro_on), (mag, mag_on)] {
            if on {
                self.send(bus, &msg, counter).await?;
            }
        }
        Ok(())
    }
}
