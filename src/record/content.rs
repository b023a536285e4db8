//! What a recording holds, independent of how Rerun laid it out in the file: compare
//! two `.rrd` files by content.
//!
//! Rerun 0.36.3 does not write the same bytes twice for the same data: every row and
//! chunk gets a time-based id (`re_tuid`: wall-clock nanoseconds and a per-thread random
//! counter), the batcher cuts chunks on a wall-clock tick, the file's footer lists its
//! stores in hash-map order, and the store info names the compiler that built the
//! writer. None of that is data. Two recordings have the same content when their stores
//! (kind, application and recording id) are the same and, store by store, their rows
//! are the same in logging order (the order of their row ids): entity path, static or
//! not, the time on each user timeline (the automatic `log_time` and `log_tick` are
//! ignored), and every component's value. Blueprint activations are compared too.
//! `vservo report` uses this to leave a committed recording untouched when a run
//! reproduces it.

use rerun::external::arrow::array::{Array, ArrayRef};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

/// One row of a recording, without its id.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    entity: String,
    is_static: bool,
    /// (timeline, time) on the user timelines, by name.
    times: Vec<(String, i64)>,
    /// (component descriptor, value), by descriptor.
    cells: Vec<(String, ArrayRef)>,
}

/// The content of a recording file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Content {
    /// The rows of each store (`kind/application/recording`), in logging order.
    stores: BTreeMap<String, Vec<Row>>,
    /// The blueprint activations: (blueprint store, make active, make default).
    activations: Vec<(String, bool, bool)>,
}

fn store_key(id: &rerun::StoreId) -> String {
    format!("{:?}/{}/{}", id.kind(), id.application_id(), id.recording_id())
}

impl Content {
    /// Decode a recording. Fails, naming the file, on a file that is not a complete
    /// recording.
    pub fn read(path: &Path) -> Result<Content, String> {
        let name = path.display();
        let file = std::fs::File::open(path).map_err(|e| format!("{name}: {e}"))?;
        let mut rows: BTreeMap<String, Vec<(rerun::log::RowId, Row)>> = BTreeMap::new();
        let mut activations = Vec::new();
        let mut messages = DecoderApp::decode_lazy(BufReader::new(file));
        for msg in messages.by_ref() {
            match msg.map_err(|e| format!("{name}: {e}"))? {
                LogMsg::SetStoreInfo(info) => {
                    rows.entry(store_key(&info.info.store_id)).or_default();
                }
                LogMsg::ArrowMsg(store_id, arrow) => {
                    let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| format!("{name}: {e}"))?;
                    let store = rows.entry(store_key(&store_id)).or_default();
                    add_rows(&chunk, store);
                }
                LogMsg::BlueprintActivationCommand(cmd) => {
                    activations.push((store_key(&cmd.blueprint_id), cmd.make_active, cmd.make_default));
                }
            }
        }
        check_footer(&messages).map_err(|e| format!("{name}: {e}"))?;
        let stores = rows
            .into_iter()
            .map(|(store, mut rows)| {
                rows.sort_by_key(|(id, _)| *id);
                (store, rows.into_iter().map(|(_, row)| row).collect())
            })
            .collect();
        Ok(Content { stores, activations })
    }

    /// The number of rows, over all stores.
    pub fn rows(&self) -> usize {
        self.stores.values().map(Vec::len).sum()
    }

    /// Where two contents first differ, in words; `None` when they are the same.
    pub fn first_difference(&self, other: &Content) -> Option<String> {
        let keys = |c: &Content| c.stores.keys().cloned().collect::<Vec<_>>();
        if keys(self) != keys(other) {
            return Some(format!("stores {:?} against {:?}", keys(self), keys(other)));
        }
        for (store, rows) in &self.stores {
            let theirs = &other.stores[store];
            if let Some(i) = (0..rows.len().min(theirs.len())).find(|&i| rows[i] != theirs[i]) {
                return Some(format!("{store}: row {i} differs (entity {})", rows[i].entity));
            }
            if rows.len() != theirs.len() {
                return Some(format!("{store}: {} rows against {}", rows.len(), theirs.len()));
            }
        }
        (self.activations != other.activations).then(|| "the blueprint activations differ".to_string())
    }
}

/// The decoder stops quietly where a file ends, even mid-way: a complete recording
/// ends with a footer (Rerun 0.36's files index their chunks there), a cut one not.
pub(crate) fn check_footer<R: std::io::BufRead>(
    decoder: &rerun::external::re_log_encoding::DecoderIterator<LogMsg, R>,
) -> Result<(), String> {
    match decoder.rrd_manifests() {
        Ok(manifests) if !manifests.is_empty() => Ok(()),
        Ok(_) => Err("cut short: it has no RRD footer (the file is incomplete)".into()),
        Err(e) => Err(format!("a damaged RRD footer ({e})")),
    }
}

fn add_rows(chunk: &Chunk, out: &mut Vec<(rerun::log::RowId, Row)>) {
    let entity = chunk.entity_path().to_string();
    let mut timelines: Vec<(String, &[i64])> = chunk
        .timelines()
        .iter()
        .map(|(name, column)| (name.as_str().to_string(), column.times_raw()))
        .filter(|(name, _)| name != "log_time" && name != "log_tick")
        .collect();
    timelines.sort_by(|a, b| a.0.cmp(&b.0));
    let mut columns: Vec<(String, &rerun::external::arrow::array::ListArray)> = chunk
        .components()
        .0
        .values()
        .map(|c| (format!("{:?}", c.descriptor), &c.list_array))
        .collect();
    columns.sort_by(|a, b| a.0.cmp(&b.0));
    for (i, row_id) in chunk.row_ids().enumerate() {
        let times = timelines
            .iter()
            .filter_map(|(name, t)| t.get(i).map(|v| (name.clone(), *v)))
            .collect();
        let cells = columns
            .iter()
            .filter(|(_, list)| list.is_valid(i))
            .map(|(descriptor, list)| (descriptor.clone(), list.value(i)))
            .collect();
        out.push((
            row_id,
            Row {
                entity: entity.clone(),
                is_static: chunk.is_static(),
                times,
                cells,
            },
        ));
    }
}

/// True when the two recordings hold the same content (see the module's notes).
pub fn same_content(a: &Path, b: &Path) -> Result<bool, String> {
    Ok(Content::read(a)? == Content::read(b)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::blueprint::{Blueprint, TimeSeriesView};
    use crate::record::{Recording, Sink};

    /// A small recording with a fixed id: `values` on `plots/x` at steps 0, 1, …,
    /// flushed after `flush_after` rows (another chunking of the same rows).
    fn write(path: &Path, values: &[f64], flush_after: usize) {
        let layout = Blueprint::new(TimeSeriesView::new("x").with_origin("/plots"));
        let recording = Recording::open_identified("content_test", "fixed", &Sink::Save(path.into()), layout).unwrap();
        let rec = &recording.rec;
        rec.log_static("meta/name", &rerun::TextDocument::new("a test"))
            .unwrap();
        for (i, v) in values.iter().enumerate() {
            rec.set_time_sequence("step", i as i64);
            rec.log("plots/x", &rerun::Scalars::single(*v)).unwrap();
            if i + 1 == flush_after {
                rec.flush_blocking().unwrap();
            }
        }
        recording.finish().unwrap();
    }

    #[test]
    fn the_same_rows_are_the_same_content_however_they_were_chunked() {
        let dir = tempfile::tempdir().unwrap();
        let values: Vec<f64> = (0..50).map(|i| (i as f64 * 0.1).sin()).collect();
        let (a, b) = (dir.path().join("a.rrd"), dir.path().join("b.rrd"));
        write(&a, &values, usize::MAX);
        write(&b, &values, 17);
        assert_ne!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "Rerun's bytes differ"
        );
        let (ca, cb) = (Content::read(&a).unwrap(), Content::read(&b).unwrap());
        assert_eq!(ca.first_difference(&cb), None);
        assert!(ca == cb && ca.rows() > 50, "{} rows", ca.rows());
    }

    #[test]
    fn one_value_changed_in_the_last_bit_is_another_content() {
        let dir = tempfile::tempdir().unwrap();
        let values: Vec<f64> = (0..50).map(|i| i as f64 / 7.0).collect();
        let mut changed = values.clone();
        changed[31] = f64::from_bits(changed[31].to_bits() + 1);
        let mut longer = values.clone();
        longer.push(1.0);
        let (a, b, c) = (
            dir.path().join("a.rrd"),
            dir.path().join("b.rrd"),
            dir.path().join("c.rrd"),
        );
        write(&a, &values, usize::MAX);
        write(&b, &changed, usize::MAX);
        write(&c, &longer, usize::MAX);
        let (ca, cb, cc) = (
            Content::read(&a).unwrap(),
            Content::read(&b).unwrap(),
            Content::read(&c).unwrap(),
        );
        let why = ca.first_difference(&cb).unwrap();
        assert!(why.contains("plots/x"), "{why}");
        assert!(ca.first_difference(&cc).unwrap().contains("rows"));
        assert!(!same_content(&a, &b).unwrap());
        // a cut file is not a recording
        let bytes = std::fs::read(&a).unwrap();
        std::fs::write(&c, &bytes[..bytes.len() / 2]).unwrap();
        assert!(Content::read(&c).is_err());
    }

    #[test]
    fn saving_over_a_file_with_the_same_content_leaves_it_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.rrd");
        write(&path, &[1.0, 2.0], usize::MAX);
        let before = std::fs::read(&path).unwrap();
        let layout = Blueprint::new(TimeSeriesView::new("x").with_origin("/plots"));
        let again = Recording::open_identified("content_test", "fixed", &Sink::Save(path.clone()), layout).unwrap();
        again
            .rec
            .log_static("meta/name", &rerun::TextDocument::new("a test"))
            .unwrap();
        for (i, v) in [1.0, 2.0].iter().enumerate() {
            again.rec.set_time_sequence("step", i as i64);
            again.rec.log("plots/x", &rerun::Scalars::single(*v)).unwrap();
        }
        assert_eq!(again.finish_with_status().unwrap(), Some((path.clone(), true)));
        assert_eq!(std::fs::read(&path).unwrap(), before, "the old bytes kept");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary file left"
        );
    }
}
