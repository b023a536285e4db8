//! The guide's tables of measured results (`docs/paper.md`, `docs/laws.md`,
//! `docs/estimators.md`) say what the committed `recordings/report.json` says (CI checks,
//! with `vservo report --compare`, that `report.json` is what the code produces).
//! Regenerate both with `vservo report --docs docs`.

use vservo::app::result_tables::{self, DOCUMENTS};

fn root() -> &'static str {
    env!("CARGO_MANIFEST_DIR")
}

fn report() -> serde_json::Value {
    let report = std::fs::read_to_string(format!("{}/recordings/report.json", root())).expect("recordings/report.json");
    serde_json::from_str(&report).expect("report.json parses")
}

fn page(name: &str) -> String {
    std::fs::read_to_string(format!("{}/docs/{name}", root())).expect("the guide's page")
}

#[test]
fn the_guide_tables_are_the_reports() {
    let report = report();
    for (name, _) in DOCUMENTS {
        let diffs =
            result_tables::check(name, &page(name), &report).expect("every block present, every run in the report");
        assert!(
            diffs.is_empty(),
            "docs/{name} differs from recordings/report.json (run `vservo report --docs docs`):\n{}",
            diffs.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("\n")
        );
    }
}

#[test]
fn a_page_without_its_block_is_an_error() {
    let e = result_tables::check("laws.md", &page("paper.md"), &report()).unwrap_err();
    assert!(e.contains("results-servo-laws"), "{e}");
}

#[test]
fn a_changed_number_in_a_table_or_in_the_report_is_caught() {
    let text = page("paper.md");
    let mut report = report();
    // the page edited: POSIT's X error in the pose-estimation table
    let block = vservo::doc_tables::block(&text, "results-pose-estimation").unwrap();
    let row = block.lines().find(|l| l.starts_with("| POSIT |")).unwrap();
    let edited_row = {
        let mut cells: Vec<String> = row.split('|').map(str::to_string).collect();
        let x: f64 = cells[2].trim().trim_matches('*').parse().unwrap();
        cells[2] = format!(" {:.2} ", x + 0.05);
        cells.join("|")
    };
    let edited = text.replacen(row, &edited_row, 1);
    let diffs = result_tables::check("paper.md", &edited, &report).unwrap();
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert_eq!(diffs[0].block, "results-pose-estimation");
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
    let diffs = result_tables::check("paper.md", &text, &report).unwrap();
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert_eq!(diffs[0].block, "results-pbvs");
    // and rewriting makes it agree again
    let rewritten = result_tables::rewrite("paper.md", &text, &report).unwrap();
    assert!(result_tables::check("paper.md", &rewritten, &report)
        .unwrap()
        .is_empty());
}
