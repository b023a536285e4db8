//! Generated blocks in Markdown documents: the tables of measured results in the guide
//! (`docs/*.md`, among them `docs/verdict.md`) are written by a command between markers, so that they cannot
//! drift from what the code measures.
//!
//! A block is everything between `<!-- generated:NAME -->` and `<!-- /generated:NAME -->`
//! (each on a line of its own). [`replace_block`] rewrites one; [`compare_blocks`] checks a
//! document against freshly generated content, comparing numbers with a relative
//! tolerance (results move in the last digit between machines when a printed value sits on
//! a rounding boundary) and everything else exactly.

use std::fmt;

/// Why a generated block could not be found or rewritten.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BlockError {
    /// The document has no such block.
    #[error("no block `{name}`: expected the lines `<!-- generated:{name} -->` and `<!-- /generated:{name} -->`")]
    Missing {
        /// The block's name.
        name: String,
    },
    /// The block's start marker appears more than once, or its end precedes its start.
    #[error("block `{name}` is malformed: {what}")]
    Malformed {
        /// The block's name.
        name: String,
        /// What is wrong.
        what: &'static str,
    },
}

fn markers(name: &str) -> (String, String) {
    (
        format!("<!-- generated:{name} -->"),
        format!("<!-- /generated:{name} -->"),
    )
}

/// Byte range of the block's content (between the marker lines, newline included).
fn content_range(text: &str, name: &str) -> Result<(usize, usize), BlockError> {
    let (open, close) = markers(name);
    let line_start = |m: &str| -> Vec<usize> {
        text.match_indices(m)
            .map(|(i, _)| i)
            .filter(|&i| i == 0 || text.as_bytes()[i - 1] == b'\n')
            .collect()
    };
    let opens = line_start(&open);
    let closes = line_start(&close);
    match (opens.as_slice(), closes.as_slice()) {
        ([], _) | (_, []) => Err(BlockError::Missing { name: name.into() }),
        ([o], [c]) => {
            let after_open = o + open.len();
            let start = match text[after_open..].find('\n') {
                Some(i) => after_open + i + 1,
                None => text.len(),
            };
            if *c < start {
                return Err(BlockError::Malformed {
                    name: name.into(),
                    what: "the end marker comes before the start marker",
                });
            }
            Ok((start, *c))
        }
        _ => Err(BlockError::Malformed {
            name: name.into(),
            what: "a marker appears more than once",
        }),
    }
}

/// The content of block `name` (without its marker lines).
///
/// ```
/// use vservo::doc_tables::block;
/// let doc = "a\n<!-- generated:t -->\n| x |\n<!-- /generated:t -->\nb\n";
/// assert_eq!(block(doc, "t").unwrap(), "| x |\n");
/// ```
pub fn block<'a>(text: &'a str, name: &str) -> Result<&'a str, BlockError> {
    let (s, e) = content_range(text, name)?;
    Ok(&text[s..e])
}

/// `text` with the content of block `name` replaced by `content` (a final newline is
/// added when missing).
///
/// ```
/// use vservo::doc_tables::replace_block;
/// let doc = "a\n<!-- generated:t -->\nold\n<!-- /generated:t -->\nb\n";
/// let new = replace_block(doc, "t", "| 1 |").unwrap();
/// assert_eq!(new, "a\n<!-- generated:t -->\n| 1 |\n<!-- /generated:t -->\nb\n");
/// ```
pub fn replace_block(text: &str, name: &str, content: &str) -> Result<String, BlockError> {
    let (s, e) = content_range(text, name)?;
    let mut out = String::with_capacity(text.len() + content.len());
    out.push_str(&text[..s]);
    out.push_str(content);
    if !content.is_empty() && !content.ends_with('\n') {
        out.push('\n');
    }
    out.push_str(&text[e..]);
    Ok(out)
}

/// One difference between a document's block and the regenerated one.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockDifference {
    /// The block's name.
    pub block: String,
    /// 1-based line within the block.
    pub line: usize,
    /// What the document says.
    pub found: String,
    /// What the code measures now.
    pub expected: String,
}

impl fmt::Display for BlockDifference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "block `{}`, line {}: the document has `{}`, regenerated `{}`",
            self.block, self.line, self.found, self.expected
        )
    }
}

/// Split a line into tokens: numbers (with sign, decimals, exponent) and the text between
/// them, so that `1.25× / 0.99×` compares number by number.
fn tokens(line: &str) -> Vec<Token<'_>> {
    let bytes = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let mut text_start = 0;
    while i < bytes.len() {
        let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
        // digits inside a word ("fig05_x", "J1", "2.5d") are text, not numbers
        let after_word = i > 0 && word(bytes[i - 1]);
        let starts_number = !after_word
            && (bytes[i].is_ascii_digit()
                || ((bytes[i] == b'-' || bytes[i] == b'+' || bytes[i] == b'.')
                    && i + 1 < bytes.len()
                    && bytes[i + 1].is_ascii_digit()));
        if !starts_number {
            i += 1;
            continue;
        }
        let mut j = i + 1;
        while j < bytes.len() && (bytes[j].is_ascii_digit() || bytes[j] == b'.') {
            j += 1;
        }
        // exponent
        if j + 1 < bytes.len() && (bytes[j] == b'e' || bytes[j] == b'E') {
            let mut k = j + 1;
            if bytes[k] == b'-' || bytes[k] == b'+' {
                k += 1;
            }
            if k < bytes.len() && bytes[k].is_ascii_digit() {
                while k < bytes.len() && bytes[k].is_ascii_digit() {
                    k += 1;
                }
                j = k;
            }
        }
        if j < bytes.len() && word(bytes[j]) {
            // a number glued to letters is part of a word
            while j < bytes.len() && word(bytes[j]) {
                j += 1;
            }
            i = j;
            continue;
        }
        if let Ok(v) = line[i..j].parse::<f64>() {
            if text_start < i {
                out.push(Token::Text(&line[text_start..i]));
            }
            out.push(Token::Number(v, &line[i..j]));
            text_start = j;
        }
        i = j;
    }
    if text_start < line.len() {
        out.push(Token::Text(&line[text_start..]));
    }
    out
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Token<'a> {
    Text(&'a str),
    /// The value and the number as printed.
    Number(f64, &'a str),
}

/// The unit of the last printed digit of a number as printed (`0.70` → 0.01).
fn last_digit_unit(printed: &str) -> f64 {
    let mantissa = printed.split(['e', 'E']).next().unwrap_or(printed);
    let exponent: i32 = printed
        .split(['e', 'E'])
        .nth(1)
        .and_then(|e| e.parse().ok())
        .unwrap_or(0);
    let decimals = mantissa.split('.').nth(1).map_or(0, str::len) as i32;
    10f64.powi(exponent - decimals)
}

/// True when two lines agree: the same text, and numbers within `relative` of each other
/// or within one unit of the last printed digit, whichever is larger (a value printed with
/// two decimals may move by 0.01 when it sits on a rounding boundary).
pub fn lines_agree(found: &str, expected: &str, relative: f64) -> bool {
    let a = tokens(found.trim_end());
    let b = tokens(expected.trim_end());
    a.len() == b.len()
        && a.iter().zip(&b).all(|(x, y)| match (x, y) {
            (Token::Text(s), Token::Text(t)) => s == t,
            (Token::Number(u, pu), Token::Number(v, pv)) => {
                let unit = last_digit_unit(pu).max(last_digit_unit(pv));
                let tol = (relative * v.abs().max(u.abs())).max(unit * 1.000_001);
                (u - v).abs() <= tol
            }
            _ => false,
        })
}

/// Compare block `name` of `text` with `expected` line by line (see [`lines_agree`]).
pub fn compare_block(
    text: &str,
    name: &str,
    expected: &str,
    relative: f64,
) -> Result<Vec<BlockDifference>, BlockError> {
    compare_lines(text, name, expected, |a, b| lines_agree(a, b, relative))
}

/// Compare block `name` of `text` with `expected` line by line, as text (trailing spaces
/// aside): for blocks generated from committed data, which give the same text every time.
pub fn compare_block_exact(text: &str, name: &str, expected: &str) -> Result<Vec<BlockDifference>, BlockError> {
    compare_lines(text, name, expected, |a, b| a.trim_end() == b.trim_end())
}

fn compare_lines(
    text: &str,
    name: &str,
    expected: &str,
    agree: impl Fn(&str, &str) -> bool,
) -> Result<Vec<BlockDifference>, BlockError> {
    let found = block(text, name)?;
    let f: Vec<&str> = found.lines().collect();
    let e: Vec<&str> = expected.lines().collect();
    let mut diffs = Vec::new();
    for i in 0..f.len().max(e.len()) {
        let (a, b) = (f.get(i).copied().unwrap_or(""), e.get(i).copied().unwrap_or(""));
        if !agree(a, b) {
            diffs.push(BlockDifference {
                block: name.into(),
                line: i + 1,
                found: a.into(),
                expected: b.into(),
            });
        }
    }
    Ok(diffs)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "# T\n\ntext\n<!-- generated:errors -->\n| m | X mm |\n|---|---|\n| posit | 0.70 |\n<!-- /generated:errors -->\nafter\n";

    #[test]
    fn block_and_replace_round_trip() {
        assert_eq!(
            block(DOC, "errors").unwrap(),
            "| m | X mm |\n|---|---|\n| posit | 0.70 |\n"
        );
        let new = replace_block(DOC, "errors", "| m |\n").unwrap();
        assert_eq!(block(&new, "errors").unwrap(), "| m |\n");
        assert!(new.starts_with("# T\n\ntext\n<!-- generated:errors -->\n"));
        assert!(new.ends_with("<!-- /generated:errors -->\nafter\n"));
        // replacing with the same content gives the same document
        assert_eq!(
            replace_block(DOC, "errors", block(DOC, "errors").unwrap()).unwrap(),
            DOC
        );
    }

    #[test]
    fn missing_and_malformed_blocks_are_errors() {
        assert_eq!(
            block(DOC, "other").unwrap_err(),
            BlockError::Missing { name: "other".into() }
        );
        let twice = format!("{DOC}<!-- generated:errors -->\n");
        assert!(matches!(block(&twice, "errors"), Err(BlockError::Malformed { .. })));
        let reversed = "<!-- /generated:x -->\n<!-- generated:x -->\n";
        assert!(matches!(block(reversed, "x"), Err(BlockError::Malformed { .. })));
        // a marker quoted inside a line is not a marker
        let quoted = "see `<!-- generated:x -->`\n";
        assert!(matches!(block(quoted, "x"), Err(BlockError::Missing { .. })));
    }

    #[test]
    fn numbers_compare_within_tolerance_and_text_exactly() {
        assert!(lines_agree("| posit | 0.70 | 1.25× |", "| posit | 0.70 | 1.25× |", 0.0));
        // one unit of the last printed digit
        assert!(lines_agree("| posit | 0.70 |", "| posit | 0.71 |", 0.0));
        assert!(!lines_agree("| posit | 0.70 |", "| posit | 0.72 |", 0.0));
        // relative tolerance
        assert!(lines_agree("| 1000 |", "| 1010 |", 0.02));
        assert!(!lines_agree("| 1000 |", "| 1030 |", 0.02));
        // text differs
        assert!(!lines_agree("| posit | 0.70 |", "| epnp | 0.70 |", 0.5));
        // a number became text
        assert!(!lines_agree("| 0.70 |", "| — |", 0.5));
        // signs, exponents and names with digits or `+`
        assert!(lines_agree(
            "| −1 | -2.5e-3 | EPnP+GN |",
            "| −1 | -2.5e-3 | EPnP+GN |",
            0.0
        ));
        assert!(!lines_agree("| -2.5e-3 |", "| 2.5e-3 |", 0.0));
        assert!(lines_agree("| fig05_x |", "| fig05_x |", 0.0));
        assert!(!lines_agree("| fig05_x |", "| fig06_x |", 0.0));
        assert!(!lines_agree("| 2.5d |", "| 2.6d |", 0.5));
        assert!(lines_agree("| J1 at 1.00° |", "| J1 at 1.01° |", 0.0));
    }

    #[test]
    fn exact_comparison_takes_no_last_digit_slack() {
        // within one unit of the last digit: the tolerant comparison accepts it, the exact one does not
        let moved = DOC.replace("0.70", "0.71");
        let expected = "| m | X mm |\n|---|---|\n| posit | 0.70 |\n";
        assert!(compare_block(&moved, "errors", expected, 1e-6).unwrap().is_empty());
        let diffs = compare_block_exact(&moved, "errors", expected).unwrap();
        assert_eq!(diffs.len(), 1);
        assert_eq!(diffs[0].line, 3);
        assert!(compare_block_exact(DOC, "errors", expected).unwrap().is_empty());
        assert!(compare_block_exact(DOC, "nothing", expected).is_err());
    }

    #[test]
    fn compare_block_reports_each_changed_line() {
        let regenerated = "| m | X mm |\n|---|---|\n| posit | 0.90 |\n";
        let d = compare_block(DOC, "errors", regenerated, 1e-6).unwrap();
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].line, 3);
        assert!(d[0].to_string().contains("0.90"));
        assert!(compare_block(DOC, "errors", block(DOC, "errors").unwrap(), 0.0)
            .unwrap()
            .is_empty());
        // a line added or removed is a difference
        let longer = format!("{}| ekf | 0.43 |\n", block(DOC, "errors").unwrap());
        assert_eq!(compare_block(DOC, "errors", &longer, 1e-6).unwrap().len(), 1);
    }
}
