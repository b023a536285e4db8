//! The main job, `vservo report`, on a folder as on a fresh clone: a second run that
//! reproduces every result leaves every file untouched (recordings compared by
//! content, `report.json` by bytes), timings go to `timings.json` only, and a
//! recording whose content changed is written again.

use std::path::Path;
use std::process::Command;
use std::time::SystemTime;

const BIN: &str = env!("CARGO_BIN_EXE_vservo");

fn report(out: &Path) -> String {
    let output = Command::new(BIN)
        .args(["report", "--out-dir", out.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Every file of a folder: name, bytes and modification time.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>, SystemTime)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let meta = e.metadata().unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
                meta.modified().unwrap(),
            )
        })
        .collect();
    files.sort_by(|a, b| a.0.cmp(&b.0));
    files
}

#[test]
fn a_second_report_leaves_every_result_file_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("recordings");
    let first = report(&out);
    assert!(first.contains("(0 unchanged"), "{first}");
    let before = snapshot(&out);
    let names: Vec<&str> = before.iter().map(|f| f.0.as_str()).collect();
    assert!(
        names.contains(&"report.json") && names.contains(&"timings.json"),
        "{names:?}"
    );
    let recordings = names.iter().filter(|n| n.ends_with(".rrd")).count();
    assert_eq!(recordings, vservo::app::REPORT_SCENARIOS.len());

    // no wall-clock timing in report.json; timings.json has them
    let results = std::fs::read_to_string(out.join("report.json")).unwrap();
    assert!(!results.contains("time_us"), "timings in report.json");
    let timings = std::fs::read_to_string(out.join("timings.json")).unwrap();
    assert!(timings.contains("median_step_time_us") && timings.contains("median_time_us"));

    std::thread::sleep(std::time::Duration::from_millis(20));
    let second = report(&out);
    assert!(second.contains(&format!("({recordings} unchanged")), "{second}");
    let after = snapshot(&out);
    for (b, a) in before.iter().zip(&after) {
        assert_eq!(b.0, a.0);
        if b.0 == "timings.json" {
            continue; // rewritten each run, untracked
        }
        assert!(b.1 == a.1, "{} was rewritten with other bytes", b.0);
        assert_eq!(b.2, a.2, "{} was written again", b.0);
    }

    // a recording that no longer matches its run (here: another run's) is replaced
    let epnp = out.join("paper_pbvs_epnp.rrd");
    std::fs::copy(out.join("paper_pbvs_posit.rrd"), &epnp).unwrap();
    let third = report(&out);
    assert!(third.contains(&format!("({} unchanged", recordings - 1)), "{third}");
    let restored = snapshot(&out);
    let epnp_after = restored.iter().find(|f| f.0 == "paper_pbvs_epnp.rrd").unwrap();
    let epnp_first = before.iter().find(|f| f.0 == "paper_pbvs_epnp.rrd").unwrap();
    assert!(epnp_after.1 != std::fs::read(out.join("paper_pbvs_posit.rrd")).unwrap());
    assert!(vservo::record::content::same_content(&epnp, &dir.path().join("x")).is_err());
    // same content as the first run's file, not the same bytes (Rerun's row ids differ)
    std::fs::write(dir.path().join("first.rrd"), &epnp_first.1).unwrap();
    assert!(vservo::record::content::same_content(&epnp, &dir.path().join("first.rrd")).unwrap());
}

#[test]
fn contents_differ_when_a_value_differs() {
    // the same scenario with another seed: same entities and row counts, other values
    let dir = tempfile::tempdir().unwrap();
    let run = |seed: &str, name: &str| {
        let out = dir.path().join(name);
        let status = Command::new(BIN)
            .args(["run", "scenarios/paper_pbvs_epnp.json", "-q", "--seed", seed, "--out"])
            .arg(&out)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .unwrap();
        assert!(status.success());
        out
    };
    let (a, b, c) = (run("11", "a.rrd"), run("11", "b.rrd"), run("12", "c.rrd"));
    use vservo::record::content::{same_content, Content};
    assert!(same_content(&a, &b).unwrap(), "the same run");
    assert!(!same_content(&a, &c).unwrap(), "another seed");
    let (ca, cc) = (Content::read(&a).unwrap(), Content::read(&c).unwrap());
    // another seed is another recording id, so the stores already differ
    let why = ca.first_difference(&cc).unwrap();
    assert!(why.starts_with("stores"), "{why}");
    assert_eq!(ca.first_difference(&Content::read(&b).unwrap()), None);
    assert!(ca.rows() > 1000, "{}", ca.rows());
}
