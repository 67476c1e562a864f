//! The sensor gateway's simulation driver: decodes the sim's truth frames and
//! samples the emulated IoT sensors from them. A hospital's gateway has a
//! hardware driver in its place; the gateway's own logic is the same.

use std::sync::Arc;

use ward_nav::Layout;
use ward_proto::{decode, DecodeError, IotReading, Keys, Truth};
use ward_sensor_gateway::SensorDriver;
use ward_sim::{EmulatedSensors, SensorPeriods};

pub struct SimSensorDriver {
    sensors: EmulatedSensors,
    truth_key: String,
}

impl SimSensorDriver {
    pub fn new(keys: &Keys, layout: Arc<Layout>, seed: u64, periods: SensorPeriods) -> Self {
        SimSensorDriver {
            sensors: EmulatedSensors::with_periods(layout, seed, periods),
            truth_key: keys.sim_truth(),
        }
    }
}

impl SensorDriver for SimSensorDriver {
    fn subscriptions(&self) -> Vec<String> {
        vec![self.truth_key.clone()]
    }

    fn on_message(
        &mut self,
        key: &str,
        payload: &[u8],
        out: &mut Vec<IotReading>,
    ) -> Result<(), DecodeError> {
        let env = decode::<Truth>(key, payload)?;
        out.extend(self.sensors.sample(&env.body));
        Ok(())
    }
}
