//! The sensor side of a step: the gyro and magnetometer samples, with the scenario's sensor
//! faults applied to what the sensors report, sent after the step's Sync.

use super::{PlantError, PlantNode};
use bus::CanBus;
use protocol::{Gyro, Mag, Message, Sync};

/// Stuck (hold the value at the window's start), spikes and bias steps, re-quantised as the
/// protocol would encode them.
fn apply_sensor_fault(
    f: &crate::faults::SensorFaults,
    t: f64,
    dt: f64,
    v: &mut [f64; 3],
    stuck: &mut Option<[f64; 3]>,
    lsb: f64,
) {
    if f.stuck(t) {
        *v = *stuck.get_or_insert(*v);
    } else {
        *stuck = None;
    }
    let o = f.offset(t, dt);
    if o != [0.0; 3] {
        for (x, d) in v.iter_mut().zip(o) {
            *x = protocol::scale::roundtrip_i16(*x + d, lsb);
        }
    }
}

impl PlantNode {
    /// Samples the sensors for step `tick` (`last`: the run's last step), applies the sensor
    /// faults and sends Sync, then the samples of the sensors that are alive.
    pub(super) async fn publish<B: CanBus>(
        &mut self,
        bus: &mut B,
        tick: u16,
        last: bool,
    ) -> Result<(), PlantError> {
        let t = self.sim.time_s();
        let dt = self.sim.scenario().sim.control_period_s;
        let mut g = self.sim.sample_gyro();
        let mut m = self.sim.sample_mag();
        // Borrowed, not cloned: `self.sim` and the stuck values are separate fields.
        let f = &self.sim.scenario().faults;
        // Sensor faults act on what the sensor reports, before it is encoded.
        apply_sensor_fault(
            &f.gyro,
            t,
            dt,
            &mut g.rate_rad_s,
            &mut self.stuck_gyro,
            protocol::scale::RATE_LSB_RAD_S,
        );
        apply_sensor_fault(
            &f.magnetometer,
            t,
            dt,
            &mut m.field_t,
            &mut self.stuck_mag,
            protocol::scale::FIELD_LSB_T,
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
        for (msg, on) in [(Message::Sync(sync), true), (gyro, gyro_on), (mag, mag_on)] {
            if on {
                self.send(bus, &msg, counter).await?;
            }
        }
        Ok(())
    }
}
