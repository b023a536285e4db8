//! Read a recording back (the rerun crate decodes its own files): which entities it
//! holds, how many rows each has on the `step` timeline, and the scalar values of the
//! time series. Used by the tests and by CI to check that a file reads back whole.

use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

/// What a recording holds, per entity path.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingSummary {
    /// Rows logged on the `step` timeline, per entity path (e.g. `/plots/fig05_x/truth`).
    pub step_rows: BTreeMap<String, usize>,
    /// Entity paths with static data.
    pub static_entities: Vec<String>,
    /// Scalar values per entity path, in step order.
    pub scalars: BTreeMap<String, Vec<(i64, f64)>>,
    /// Number of blueprint stores seen.
    pub blueprints: usize,
    /// Scalar values on sequence timelines other than `step`, per timeline and entity
    /// path, in timeline order (a sweep's plots run along `noise_mpx`).
    pub other_timelines: BTreeMap<String, BTreeMap<String, Vec<(i64, f64)>>>,
}

/// Decode a `.rrd` file. Fails on a file that is not a recording or is cut short.
pub fn read_recording(path: &Path) -> Result<RecordingSummary, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut summary = RecordingSummary::default();
    let scalar_id = rerun::Scalars::descriptor_scalars().component;
    for msg in DecoderApp::decode_lazy(BufReader::new(file)) {
        let msg = msg.map_err(|e| format!("{}: {e}", path.display()))?;
        match msg {
            LogMsg::SetStoreInfo(info) => {
                if info.info.store_id.is_blueprint() {
                    summary.blueprints += 1;
                }
            }
            LogMsg::ArrowMsg(store_id, arrow) => {
                if store_id.is_blueprint() {
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| format!("{}: {e}", path.display()))?;
                let entity = chunk.entity_path().to_string();
                if chunk.is_static() {
                    summary.static_entities.push(entity.clone());
                    continue;
                }
                let Some(steps) = chunk.timelines().get(&rerun::TimelineName::from_static_str("step")) else {
                    for (name, timeline) in chunk.timelines() {
                        if name.as_str() == "time" || name.as_str() == "log_time" || name.as_str() == "log_tick" {
                            continue;
                        }
                        let values: Vec<f64> = chunk
                            .iter_component::<rerun::components::Scalar>(scalar_id)
                            .map(|row| row.first().map(|s| s.0 .0).unwrap_or(f64::NAN))
                            .collect();
                        if !values.is_empty() {
                            summary
                                .other_timelines
                                .entry(name.to_string())
                                .or_default()
                                .entry(entity.clone())
                                .or_default()
                                .extend(timeline.times_raw().iter().copied().zip(values));
                        }
                    }
                    continue;
                };
                *summary.step_rows.entry(entity.clone()).or_default() += chunk.num_rows();
                let step_values: Vec<i64> = steps.times_raw().to_vec();
                let values: Vec<f64> = chunk
                    .iter_component::<rerun::components::Scalar>(scalar_id)
                    .map(|row| row.first().map(|s| s.0 .0).unwrap_or(f64::NAN))
                    .collect();
                if !values.is_empty() {
                    let series = summary.scalars.entry(entity).or_default();
                    series.extend(step_values.into_iter().zip(values));
                }
            }
            LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    for series in summary
        .scalars
        .values_mut()
        .chain(summary.other_timelines.values_mut().flat_map(|t| t.values_mut()))
    {
        series.sort_by_key(|(s, _)| *s);
    }
    summary.static_entities.sort();
    summary.static_entities.dedup();
    Ok(summary)
}
