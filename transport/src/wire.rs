//! Conversion between the evaluator's [`Outcome`] and the wire type of `hmas-proto`.
//!
//! Pure functions only: the transport (worker binary, coordinator pool) fills and checks the
//! identity fields (`run_id`, `generation`, `index`, `worker_id`, `eval_ns`).

use hmas_model::evaluator::{Outcome, Status};
use hmas_proto::status;

/// The wire form of `o`; identity fields are zero, the transport sets them.
pub fn to_wire(o: &Outcome) -> hmas_proto::Outcome {
    hmas_proto::Outcome {
        run_id: 0,
        generation: 0,
        index: 0,
        status: o.status as u32,
        worker_id: 0,
        feasible: u32::from(o.feasible),
        reserved: 0,
        rms: o.rms,
        ratios: o.ratios,
        force_rms: o.force_rms,
        comfort: o.comfort,
        comfort_ratios: o.comfort_ratios,
        force_peak: o.force_peak,
        force_rate_rms: o.force_rate_rms,
        power_pos: o.power_pos,
        margin: o.margin,
        h: o.h,
        violation: o.violation,
        fitness: o.fitness,
        eval_ns: 0,
    }
}

/// The evaluator outcome carried by `w`. A candidate lost with its worker
/// ([`status::WORKER_LOST`]) or an unknown status becomes `Outcome::failed(ResponseFailed)`.
pub fn from_wire(w: &hmas_proto::Outcome) -> Outcome {
    match Status::from_code(w.status) {
        Some(status) if w.status != status::WORKER_LOST => Outcome {
            status,
            rms: w.rms,
            ratios: w.ratios,
            force_rms: w.force_rms,
            comfort: w.comfort,
            comfort_ratios: w.comfort_ratios,
            force_peak: w.force_peak,
            force_rate_rms: w.force_rate_rms,
            power_pos: w.power_pos,
            margin: w.margin,
            h: w.h,
            violation: w.violation,
            feasible: w.feasible != 0,
            fitness: w.fitness,
        },
        _ => Outcome::failed(Status::ResponseFailed),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmas_model::config::{Config, DEFAULT_CONFIG};
    use hmas_model::evaluator::Evaluator;

    #[test]
    fn round_trip_is_bit_exact() {
        let ev = Evaluator::from_config(&Config::from_toml_str(DEFAULT_CONFIG).unwrap()).unwrap();
        let mut w = [1.0e3; 15];
        w[3] = 1.0e9;
        let o = ev.evaluate(&w);
        let back = from_wire(&to_wire(&o));
        assert_eq!(back.status, o.status);
        assert_eq!(back.feasible, o.feasible);
        assert_eq!(back.bits(), o.bits());

        let failed = Outcome::failed(Status::CareFailed);
        let back = from_wire(&to_wire(&failed));
        assert_eq!(back.status, Status::CareFailed);
        assert_eq!(back.bits(), failed.bits());
    }

    #[test]
    fn lost_and_unknown_become_failed() {
        let lost = from_wire(&hmas_proto::Outcome::worker_lost(1, 2, 3));
        assert_eq!(lost.status, Status::ResponseFailed);
        assert!(!lost.feasible);
        assert_eq!(
            lost.fitness,
            Outcome::failed(Status::ResponseFailed).fitness
        );
        let mut w = to_wire(&Outcome::failed(Status::Ok));
        w.status = 42;
        assert_eq!(from_wire(&w).status, Status::ResponseFailed);
    }
}
