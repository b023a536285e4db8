//! `vservo verdict`: run the studies of the paper's three claims ([`crate::study`]),
//! write their recordings and `verdict.json` into the output folder, and rewrite the
//! generated tables of `docs/verdict.md` — or, with `--check`, fail when the document
//! no longer says what the studies measure ([`report::CHECK_TOLERANCE`]).

use super::AppError;
use crate::doc_tables::BlockDifference;
use crate::files::{check_writable, write_atomically};
use crate::record::verdict::{record_all, FILES};
use crate::scenario::Scenario;
use crate::study::{report, Verdict, VerdictConfig, LOOP_SCENARIO, PATH_SCENARIO};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `vservo verdict` is asked to do.
#[derive(Debug, Clone)]
pub struct VerdictOptions {
    /// The document whose generated blocks are rewritten or checked.
    pub doc: PathBuf,
    /// The folder of the scenarios the studies start from.
    pub scenarios: PathBuf,
    /// Where the recordings and `verdict.json` go.
    pub out_dir: PathBuf,
    /// Compare the document with the regenerated blocks instead of rewriting it.
    pub check: bool,
    /// The studies' sizes.
    pub config: VerdictConfig,
}

/// What it did.
#[derive(Debug, Clone)]
pub struct VerdictOutput {
    /// What the studies measured.
    pub verdict: Verdict,
    /// The lines of the document that differ from the regenerated blocks (`--check`).
    pub differences: Vec<BlockDifference>,
    /// True when the document was rewritten (it changed).
    pub rewritten: bool,
    /// The recordings written.
    pub recordings: Vec<PathBuf>,
    /// `verdict.json`.
    pub json: PathBuf,
    /// Wall time of the studies (s).
    pub studies_s: f64,
}

/// The Markdown of one claim for its recording's text tab: its findings, then its tables.
fn claim_text(title: &str, blocks: &[(&str, String)], names: &[&str]) -> String {
    let mut out = format!("# {title}\n\nFrom `vservo verdict`; the same text and tables as in `docs/verdict.md`.\n\n");
    for name in names {
        if let Some((_, content)) = blocks.iter().find(|(n, _)| n == name) {
            out.push_str(content);
            out.push('\n');
        }
    }
    out
}

/// Run the studies and rewrite (or check) the document; `progress` is told each study's
/// name as it starts. Bad input — an unreadable document, a missing block, a scenario
/// that does not load, an unwritable output folder — fails before any study runs.
pub fn run(options: &VerdictOptions, progress: &mut dyn FnMut(&str)) -> Result<VerdictOutput, AppError> {
    let doc_name = options.doc.display().to_string();
    let doc =
        std::fs::read_to_string(&options.doc).map_err(|e| AppError::Input(format!("{doc_name}: cannot read: {e}")))?;
    report::check_markers(&doc).map_err(|e| AppError::Input(format!("{doc_name}: {e}")))?;
    for name in [PATH_SCENARIO, LOOP_SCENARIO] {
        Scenario::load(&options.scenarios.join(name)).map_err(|e| AppError::Input(e.to_string()))?;
    }
    let json = options.out_dir.join("verdict.json");
    for name in FILES.iter().copied().chain(std::iter::once("verdict.json")) {
        check_writable(&options.out_dir.join(name), true).map_err(AppError::Input)?;
    }
    if !options.check {
        check_writable(&options.doc, false).map_err(AppError::Input)?;
    }
    let clock = Instant::now();
    let verdict = crate::study::run(&options.config, &options.scenarios, progress).map_err(AppError::Run)?;
    let studies_s = clock.elapsed().as_secs_f64();
    let blocks = report::render(&verdict).map_err(AppError::Run)?;
    let identity = serde_json::to_string(&verdict).map_err(|e| AppError::Run(e.to_string()))?;
    let texts = [
        claim_text(
            "Claim 1: POSIT, good in orientation and poor in translation?",
            &blocks,
            &[
                "claim1-findings",
                "claim1-path",
                "claim1-noise-free",
                "claim1-sweep",
                "claim1-centroid",
            ],
        ),
        claim_text(
            "Claim 2: the EKF, better and dependent on r and q?",
            &blocks,
            &["claim2-findings", "claim2-summary", "claim2-grid"],
        ),
        claim_text(
            "Claim 3: a better estimate, a better PBVS response?",
            &blocks,
            &["claim3-findings", "claim3-stop", "claim3-settled", "claim3-correlation"],
        ),
    ];
    let recordings = record_all(
        &verdict,
        [texts[0].as_str(), texts[1].as_str(), texts[2].as_str()],
        &options.out_dir,
        &identity,
    )
    .map_err(|e| AppError::Run(e.to_string()))?;
    let pretty = serde_json::to_string_pretty(&verdict).map_err(|e| AppError::Run(e.to_string()))?;
    write_atomically(&json, format!("{pretty}\n").as_bytes()).map_err(AppError::Run)?;
    let (differences, rewritten) = if options.check {
        (
            report::check(&doc, &blocks).map_err(|e| AppError::Run(format!("{doc_name}: {e}")))?,
            false,
        )
    } else {
        let new = report::rewrite(&doc, &blocks).map_err(|e| AppError::Run(format!("{doc_name}: {e}")))?;
        let changed = new != doc;
        if changed {
            write_atomically(&options.doc, new.as_bytes()).map_err(AppError::Run)?;
        }
        (Vec::new(), changed)
    };
    Ok(VerdictOutput {
        verdict,
        differences,
        rewritten,
        recordings,
        json,
        studies_s,
    })
}

/// The error `--check` ends with when the document differs.
pub fn check_failure(doc: &Path, differences: &[BlockDifference]) -> AppError {
    AppError::Run(format!(
        "{}: {} line(s) of the generated tables differ from what the studies measure beyond the tolerance {} (first: {}); run `vservo verdict` to rewrite them",
        doc.display(),
        differences.len(),
        report::CHECK_TOLERANCE,
        differences.first().map(|d| d.to_string()).unwrap_or_default()
    ))
}
