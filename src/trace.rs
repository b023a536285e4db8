//! `--trace FILE.csv`: one row per step for analysis in other tools. Written under a
//! temporary name and renamed when complete.
//!
//! Columns, pose-estimation experiment: `step, time, camera_x…camera_qw` (the camera in
//! the world frame, here the target frame: translation in m, quaternion x, y, z, w),
//! `true_X…true_yaw` (the target in the camera frame, m and rad, eq. 1 angles), then
//! `<estimator>_X…<estimator>_yaw` per estimator (empty when it failed on that frame).
//!
//! Columns, PBVS experiment: `run, step, time, q1…qn` (DH joint angles, rad),
//! `camera_x…camera_qw` (the camera in the robot base frame), `true_X…true_yaw`,
//! `est_X…est_yaw` (the estimate in the loop; empty for the truth run or a failed
//! estimate), `error_tx…error_rz` (the control law's error [t (m), θu (rad)]), then what
//! the robot was asked and did (base frame, m/s and rad/s; empty on a step that did not
//! move): `twist_vx…twist_wz` (the flange twist commanded, after any latency),
//! `achieved_vx…achieved_wz` (what the executed joint rates produce),
//! `residual_vx…residual_wz` (the part no joint rates can produce) and
//! `limited_vx…limited_wz` (what joint limits and saturation removed).

use crate::geometry::{vector_from_pose, Pose};
use crate::sim::pbvs::{PbvsRunStart, PbvsStep};
use crate::sim::pose_estimation::PoseStep;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

const POSE: [&str; 6] = ["X", "Y", "Z", "roll", "pitch", "yaw"];
const TWIST: [&str; 6] = ["vx", "vy", "vz", "wx", "wy", "wz"];
const CAMERA: [&str; 7] = [
    "camera_x",
    "camera_y",
    "camera_z",
    "camera_qx",
    "camera_qy",
    "camera_qz",
    "camera_qw",
];

/// A CSV trace being written.
pub struct Trace {
    out: BufWriter<File>,
    path: PathBuf,
    /// The temporary file, removed if the trace is dropped unfinished.
    tmp: crate::files::PartFile,
}

fn io_err(path: &Path, e: std::io::Error) -> String {
    format!("{}: {e}", path.display())
}

fn pose_cells(pose: &Pose) -> Vec<String> {
    vector_from_pose(pose).iter().map(|v| format!("{v:.9}")).collect()
}

fn camera_cells(pose: &Pose) -> Vec<String> {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
        .iter()
        .map(|v| format!("{v:.9}"))
        .collect()
}

impl Trace {
    /// Create the file (under a temporary name) and write the header.
    pub fn create(path: &Path, header: &[String]) -> Result<Trace, String> {
        let tmp = crate::files::temporary_path(path);
        let file = File::create(&tmp).map_err(|e| io_err(path, e))?;
        let mut t = Trace {
            out: BufWriter::new(file),
            path: path.to_path_buf(),
            tmp: crate::files::PartFile::new(tmp),
        };
        t.row(header)?;
        Ok(t)
    }

    fn row(&mut self, cells: &[String]) -> Result<(), String> {
        writeln!(self.out, "{}", cells.join(",")).map_err(|e| io_err(&self.path, e))
    }

    /// Flush and move the complete file to its final name.
    pub fn finish(self) -> Result<(), String> {
        let Trace { out, path, tmp } = self;
        let file = out.into_inner().map_err(|e| io_err(&path, e.into_error()))?;
        file.sync_all().map_err(|e| io_err(&path, e))?;
        drop(file);
        std::fs::rename(tmp.path(), &path).map_err(|e| io_err(&path, e))?;
        tmp.keep();
        Ok(())
    }

    /// The header of a pose-estimation trace.
    pub fn pose_estimation_header(estimators: &[crate::estimate::Method]) -> Vec<String> {
        let mut h: Vec<String> = vec!["step".into(), "time".into()];
        h.extend(CAMERA.iter().map(|s| s.to_string()));
        h.extend(POSE.iter().map(|c| format!("true_{c}")));
        for m in estimators {
            h.extend(POSE.iter().map(|c| format!("{m}_{c}")));
        }
        h
    }

    /// One pose-estimation frame.
    pub fn pose_estimation_row(&mut self, s: &PoseStep) -> Result<(), String> {
        let mut cells = vec![s.step.to_string(), format!("{:.6}", s.time)];
        cells.extend(camera_cells(&s.camera_from_target.inverse()));
        cells.extend(pose_cells(&s.camera_from_target));
        for r in &s.results {
            match &r.outcome {
                Ok(e) => cells.extend(pose_cells(&e.camera_from_target)),
                Err(_) => cells.extend(std::iter::repeat_n(String::new(), 6)),
            }
        }
        self.row(&cells)
    }

    /// The header of a PBVS trace for an arm of `joints` joints.
    pub fn pbvs_header(joints: usize) -> Vec<String> {
        let mut h: Vec<String> = vec!["run".into(), "step".into(), "time".into()];
        h.extend((1..=joints).map(|j| format!("q{j}")));
        h.extend(CAMERA.iter().map(|s| s.to_string()));
        h.extend(POSE.iter().map(|c| format!("true_{c}")));
        h.extend(POSE.iter().map(|c| format!("est_{c}")));
        h.extend(["error_tx", "error_ty", "error_tz", "error_rx", "error_ry", "error_rz"].map(String::from));
        for part in ["twist", "achieved", "residual", "limited"] {
            h.extend(TWIST.iter().map(|c| format!("{part}_{c}")));
        }
        h
    }

    /// One PBVS step.
    pub fn pbvs_row(&mut self, run: &PbvsRunStart, s: &PbvsStep) -> Result<(), String> {
        let mut cells = vec![run.run.name.clone(), s.step.to_string(), format!("{:.6}", s.time)];
        cells.extend(s.q.iter().map(|v| format!("{v:.9}")));
        cells.extend(camera_cells(&s.base_from_camera));
        cells.extend(pose_cells(&s.camera_from_target));
        match &s.estimate {
            Some(e) => cells.extend(pose_cells(&e.camera_from_target)),
            None => cells.extend(std::iter::repeat_n(String::new(), 6)),
        }
        match &s.control {
            Some(c) => cells.extend(c.error.iter().map(|v| format!("{v:.9}"))),
            None => cells.extend(std::iter::repeat_n(String::new(), 6)),
        }
        match &s.motion {
            Some(m) => {
                for twist in [
                    &m.commanded_twist_base,
                    &m.achieved_twist_base,
                    &m.least_squares_residual,
                    &m.limited_twist_base,
                ] {
                    cells.extend(twist.iter().map(|v| format!("{v:.9}")));
                }
            }
            None => cells.extend(std::iter::repeat_n(String::new(), 24)),
        }
        self.row(&cells)
    }
}
