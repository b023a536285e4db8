//! Build a scenario in code — a free-flying camera servoing with EPnP+GN to a cube seen
//! from an oblique desired pose — run it, record it, and read the metrics.
//!
//! ```text
//! cargo run --release --example custom_scenario -- /tmp/custom.rrd
//! rerun /tmp/custom.rrd
//! ```

use vservo::app::{run_scenario, RunMetrics};
use vservo::camera::{Camera, ImageNoise};
use vservo::estimate::{EstimatorParams, Method};
use vservo::record::Sink;
use vservo::scenario::{ConfigurationSpec, PbvsSpec, PoseSpec, RobotKind, RobotSpec, Scenario, TargetSpec};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "custom.rrd".into());
    let flange = |xyz: [f64; 3], rpy_deg: [f64; 3]| ConfigurationSpec {
        flange: Some(PoseSpec { xyz, rpy_deg }),
        ..ConfigurationSpec::default()
    };
    let scenario = Scenario {
        name: "custom_free_flyer".into(),
        description: "A free-flying camera servoing with EPnP+GN, built in code".into(),
        seed: 1,
        period: 0.04,
        camera: Camera::default(),
        target: TargetSpec::default(),
        noise: ImageNoise {
            sigma: 0.5,
            ..ImageNoise::default()
        },
        estimators: vec![Method::EpnpGn],
        estimator_params: EstimatorParams::default(),
        pose_estimation: None,
        pbvs: Some(PbvsSpec {
            gain: vservo::control::Gain::Constant(1.5),
            max_steps: 300,
            include_truth: true,
            ..PbvsSpec::new(
                RobotSpec {
                    model: RobotKind::FreeFlyer,
                    links: Vec::new(),
                    lower_deg: None,
                    upper_deg: None,
                    max_speed_deg_s: None,
                },
                // the cube 0.5 m in front of the base, the camera looks along +x (roll −90°, yaw −90°)
                PoseSpec {
                    xyz: [0.5, 0.0, 0.0],
                    rpy_deg: [0.0, 0.0, 0.0],
                },
                flange([0.2, 0.03, 0.02], [-85.0, 5.0, -95.0]),
                flange([0.05, 0.1, -0.05], [-70.0, -10.0, -80.0]),
            )
        }),
    };
    scenario.validate("custom_scenario.rs")?;
    let (metrics, written) = run_scenario(&scenario, &Sink::Save(out.into()))?;
    print!("{}", metrics.table());
    if let RunMetrics::Pbvs(m) = &metrics {
        for run in &m.runs {
            println!("{}: {} after {} steps", run.run, run.stop, run.steps);
        }
    }
    if let Some(p) = written {
        println!("wrote {}", p.display());
    }
    Ok(())
}
