//! The README's tables of measured results say what the committed `recordings/report.json`
//! says (CI checks, with `vservo report --compare`, that `report.json` is what the code
//! produces). Regenerate both with `vservo report --readme README.md`.

use vservo::app::readme;

fn committed() -> (String, serde_json::Value) {
    let root = env!("CARGO_MANIFEST_DIR");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).expect("README.md");
    let report = std::fs::read_to_string(format!("{root}/recordings/report.json")).expect("recordings/report.json");
    (readme, serde_json::from_str(&report).expect("report.json parses"))
}

#[test]
fn the_readme_tables_are_the_reports() {
    let (text, report) = committed();
    let diffs = readme::check(&text, &report).expect("every block present, every run in the report");
    assert!(
        diffs.is_empty(),
        "README.md differs from recordings/report.json (run `vservo report --readme README.md`):\n{}",
        diffs.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("\n")
    );
}

#[test]
fn a_changed_number_in_a_table_or_in_the_report_is_caught() {
    let (text, mut report) = committed();
    // the README edited: POSIT's X error in the pose-estimation table
    let block = vservo::doc_tables::block(&text, "readme-pose-estimation").unwrap();
    let row = block.lines().find(|l| l.starts_with("| POSIT |")).unwrap();
    let edited_row = {
        let mut cells: Vec<String> = row.split('|').map(str::to_string).collect();
        let x: f64 = cells[2].trim().trim_matches('*').parse().unwrap();
        cells[2] = format!(" {:.2} ", x + 0.05);
        cells.join("|")
    };
    let edited = text.replacen(row, &edited_row, 1);
    let diffs = readme::check(&edited, &report).unwrap();
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert_eq!(diffs[0].block, "readme-pose-estimation");
    // the report changed: EPnP's steps in the comparison run
    let runs = report["runs"].as_array_mut().unwrap();
    let compare = runs
        .iter_mut()
        .find(|r| r["scenario"] == "scenarios/compare_pbvs_estimators.json")
        .unwrap();
    let epnp = compare["metrics"]["runs"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|r| r["run"] == "epnp")
        .unwrap();
    epnp["steps"] = serde_json::json!(epnp["steps"].as_u64().unwrap() + 3);
    let diffs = readme::check(&text, &report).unwrap();
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert_eq!(diffs[0].block, "readme-pbvs");
    // and rewriting makes it agree again
    let rewritten = readme::rewrite(&text, &report).unwrap();
    assert!(readme::check(&rewritten, &report).unwrap().is_empty());
}
