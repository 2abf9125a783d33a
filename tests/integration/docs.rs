//! Every document the repository cites exists in the repository (docs/verification.md,
//! "Documents the repository cites"). A clone holds nothing outside its own tree, so a
//! comment, message or page that names a missing `*.md`, a Markdown link to a missing file
//! or heading, or a folder beside the repository is a dangling reference.
//!
//! Scanned: every `.rs`, `.py`, `.md`, `.toml` and `.sh` file, and the scripts without an
//! extension in `scripts/` and `.ci/`, outside build output, the virtual environment and
//! the fuzz inputs (and this file, whose own test cites missing documents on purpose). Checked on each line:
//! - a token ending in `.md` (`docs/math.md`, `README.md`, `../benches/README.md`) names a
//!   file: relative to the citing file, to the repository root, or (a bare name) in
//!   `docs/`;
//! - a quoted heading after a cited document (`docs/live.md, "Sensor health"`) begins one
//!   of that document's headings;
//! - in Markdown, a relative link `[text](path#anchor)` names a file and, with an anchor, one
//!   of its headings (as GitHub makes anchors from headings);
//! - nothing names the folder beside the repository that design notes once lived in.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::common::repo;

/// Folders whose files are not the repository's text: build output, environments, data.
const SKIP_DIRS: &[&str] = &[
    ".git",
    "target",
    ".venv",
    "__pycache__",
    "node_modules",
    "tests/fuzz/corpus",
    "tests/fuzz/seeds",
    "tests/fuzz/artifacts",
    "tests/fuzz/coverage",
    "tests/data",
];
/// This file: its checker's own test writes dangling references on purpose.
const THIS_FILE: &str = "tests/integration/docs.rs";
const EXTENSIONS: &[&str] = &["rs", "py", "md", "toml", "sh"];
/// Folders whose files without an extension are scripts.
const SCRIPT_DIRS: &[&str] = &["scripts", ".ci"];

/// The files to scan, as paths relative to `root`, sorted.
fn text_files(root: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let rel = path.strip_prefix(root).unwrap().to_path_buf();
            let rel_s = rel.to_string_lossy().replace('\\', "/");
            let name = entry.file_name().to_string_lossy().into_owned();
            let Ok(kind) = entry.file_type() else {
                continue;
            };
            if kind.is_dir() {
                if !SKIP_DIRS.contains(&name.as_str()) && !SKIP_DIRS.contains(&rel_s.as_str()) {
                    walk(root, &path, out);
                }
                continue;
            }
            if !kind.is_file() {
                continue;
            }
            let ext = path.extension().and_then(|e| e.to_str());
            let parent = rel.parent().map(|p| p.to_string_lossy().into_owned());
            let script = ext.is_none() && SCRIPT_DIRS.contains(&parent.as_deref().unwrap_or(""));
            if rel_s != THIS_FILE && (script || ext.is_some_and(|e| EXTENSIONS.contains(&e))) {
                out.push(rel);
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

/// GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// A Markdown file's headings (text, without the `#`s), outside fenced code.
fn headings(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let hashes = line.chars().take_while(|c| *c == '#').count();
        if (1..=6).contains(&hashes) && line[hashes..].starts_with(' ') {
            out.push(line[hashes..].trim().to_string());
        }
    }
    out
}

/// The anchors of a Markdown file, with GitHub's `-1`, `-2` suffixes for repeats.
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = BTreeSet::new();
    for h in headings(text) {
        let a = anchor(&h.replace('`', ""));
        let n = seen.entry(a.clone()).or_insert(0);
        out.insert(if *n == 0 {
            a.clone()
        } else {
            format!("{a}-{n}")
        });
        *n += 1;
    }
    out
}

fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')
}

/// The tokens ending in `.md` on a line, with the rest of the line after each.
fn md_tokens(line: &str) -> Vec<(&str, &str)> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(at) = line[from..].find(".md") {
        let end = from + at + 3;
        from = end;
        let next = line[end..].chars().next();
        if next.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
            continue;
        }
        let start = line[..end - 3]
            .char_indices()
            .rev()
            .take_while(|(_, c)| is_path_char(*c))
            .last()
            .map_or(end - 3, |(i, _)| i);
        let raw = &line[start..end];
        let token = raw.trim_start_matches('/');
        let stem = token.rsplit('/').next().unwrap_or("");
        // `*.md`, `.md` alone, and addresses (`https://...`) are not citations of a file.
        if stem == ".md" || (raw.starts_with("//") && line[..start].ends_with(':')) {
            continue;
        }
        out.push((token, &line[end..]));
    }
    out
}

/// The quoted heading right after a cited document, if the quote closes on the line:
/// `, "Sensor health"`, ` "Temperature"` or `, \"Sensor health\"`.
fn quoted_heading(rest: &str) -> Option<&str> {
    let rest = rest.strip_prefix(',').unwrap_or(rest);
    let rest = rest.strip_prefix(' ')?;
    let rest = rest.strip_prefix('\\').unwrap_or(rest);
    let rest = rest.strip_prefix('"')?;
    let end = rest.find('"')?;
    Some(rest[..end].trim_end_matches('\\'))
}

/// The relative links `](target)` of a Markdown line.
fn md_links(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(at) = line[from..].find("](") {
        let start = from + at + 2;
        let Some(len) = line[start..].find(')') else {
            break;
        };
        from = start + len;
        let target = line[start..start + len].trim();
        let external = ["http://", "https://", "mailto:"]
            .iter()
            .any(|p| target.starts_with(p));
        if !target.is_empty() && !external {
            out.push(target);
        }
    }
    out
}

/// `line` with the targets of its Markdown links left out.
fn without_link_targets(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(at) = rest.find("](") {
        out.push_str(&rest[..at + 2]);
        rest = &rest[at + 2..];
        match rest.find(')') {
            Some(end) => rest = &rest[end..],
            None => break,
        }
    }
    out.push_str(rest);
    out
}

/// Every dangling reference under `root`, as `file:line: what`.
fn dangling(root: &Path) -> Vec<String> {
    let files = text_files(root);
    let beside = format!("{}/{}", "..", "shared");
    let mut cache: BTreeMap<PathBuf, Option<String>> = BTreeMap::new();
    let mut read = |p: &Path| -> Option<String> {
        cache
            .entry(p.to_path_buf())
            .or_insert_with(|| std::fs::read_to_string(root.join(p)).ok())
            .clone()
    };
    let normal = |p: PathBuf| -> PathBuf {
        let mut out = PathBuf::new();
        for c in p.components() {
            match c {
                std::path::Component::ParentDir => {
                    out.pop();
                }
                std::path::Component::CurDir => {}
                c => out.push(c),
            }
        }
        out
    };
    let mut found = Vec::new();
    for file in &files {
        let Some(text) = read(file) else { continue };
        let dir = file.parent().unwrap_or(Path::new("")).to_path_buf();
        let is_md = file.extension().is_some_and(|e| e == "md");
        let mut fenced = false;
        for (n, line) in text.lines().enumerate() {
            let at = format!("{}:{}", file.display(), n + 1);
            if line.contains(&beside) {
                found.push(format!("{at}: names {beside}, outside the repository"));
            }
            // In Markdown a link's target is checked as a link, below, not as a token.
            let prose = if is_md {
                without_link_targets(line)
            } else {
                line.to_string()
            };
            for (token, rest) in md_tokens(&prose) {
                let candidates = if token.contains('/') {
                    vec![normal(dir.join(token)), normal(PathBuf::from(token))]
                } else {
                    vec![
                        dir.join(token),
                        PathBuf::from(token),
                        Path::new("docs").join(token),
                    ]
                };
                let Some(target) = candidates.into_iter().find(|c| root.join(c).is_file()) else {
                    found.push(format!("{at}: cites {token}, which does not exist"));
                    continue;
                };
                if let Some(h) = quoted_heading(rest) {
                    let text = read(&target).unwrap_or_default();
                    if !headings(&text).iter().any(|x| x.starts_with(h)) {
                        found.push(format!("{at}: cites \"{h}\" in {token}: no such heading"));
                    }
                }
            }
            if !is_md {
                continue;
            }
            if line.trim_start().starts_with("```") {
                fenced = !fenced;
            }
            if fenced {
                continue;
            }
            for link in md_links(line) {
                let (path, frag) = link.split_once('#').unwrap_or((link, ""));
                let target = if path.is_empty() {
                    file.clone()
                } else {
                    normal(dir.join(path))
                };
                if !root.join(&target).exists() {
                    found.push(format!("{at}: links to {link}: {path} does not exist"));
                    continue;
                }
                if !frag.is_empty() {
                    let text = read(&target).unwrap_or_default();
                    if !anchors(&text).contains(frag) {
                        found.push(format!("{at}: links to {link}: no heading #{frag}"));
                    }
                }
            }
        }
    }
    found
}

#[test]
fn every_cited_document_exists_and_nothing_names_a_folder_outside_the_repository() {
    let root = repo();
    let files = text_files(&root);
    // A walk that found (almost) nothing would pass without checking anything.
    for must in ["README.md", "docs/math.md", "src/lib.rs", "scripts/test"] {
        assert!(
            files.iter().any(|f| f == Path::new(must)),
            "{must} was not scanned; scanned {} files",
            files.len()
        );
    }
    let found = dangling(&root);
    assert!(
        found.is_empty(),
        "dangling references:\n{}",
        found.join("\n")
    );
}

/// docs/math.md names, for each formula, the test that holds it: each such name (a
/// backticked identifier of four words or more) must be a function in the repository.
#[test]
fn every_test_docs_math_names_exists() {
    let root = repo();
    let mut functions = BTreeSet::new();
    for file in text_files(&root) {
        if file.extension().is_some_and(|e| e == "rs") {
            let text = std::fs::read_to_string(root.join(&file)).unwrap_or_default();
            for part in text.split("fn ").skip(1) {
                let name: String = part
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                functions.insert(name);
            }
        }
    }
    // Fences (three backticks) would flip the alternation of inline code spans.
    let math = std::fs::read_to_string(root.join("docs/math.md"))
        .unwrap()
        .replace("```", "");
    let named: Vec<&str> = math
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|t| {
            t.matches('_').count() >= 3
                && t.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        })
        .collect();
    assert!(
        named.len() >= 30,
        "only {} test names in docs/math.md",
        named.len()
    );
    let missing: Vec<&&str> = named.iter().filter(|t| !functions.contains(**t)).collect();
    assert!(
        missing.is_empty(),
        "docs/math.md names tests that do not exist: {missing:?}"
    );
}

/// The checker itself finds each kind of dangling reference, and only those.
#[test]
fn the_checker_names_file_and_line_of_each_dangling_reference() {
    let dir = crate::common::scratch();
    let root = dir.path();
    std::fs::create_dir_all(root.join("docs")).unwrap();
    std::fs::create_dir_all(root.join("src")).unwrap();
    std::fs::write(root.join("docs/a.md"), "# A\n\n## Sensor health\n\ntext\n").unwrap();
    let beside = format!("{}/{}", "..", "shared");
    let lib = [
        "//! Fine: docs/a.md, \"Sensor health\" and docs/a.md.",
        "//! Gone: docs/b.md.",
        "//! Wrong heading: docs/a.md, \"Frames\".",
        "//! A bare name: NOTES.md.",
        &format!("//! Beside: {beside}/seed/paper.md"),
        "//! An address is not a file: https://example.org/x.md",
    ]
    .join("\n");
    std::fs::write(root.join("src/lib.rs"), lib).unwrap();
    let readme = [
        "# R",
        "[ok](docs/a.md#sensor-health) [ok](#r) [web](https://example.org/y.md)",
        "[gone](docs/c.md) [no anchor](docs/a.md#frames)",
        "```",
        "[in code](nowhere.txt)",
        "```",
    ]
    .join("\n");
    std::fs::write(root.join("README.md"), readme).unwrap();
    let found = dangling(root);
    let expect = [
        "README.md:3: links to docs/c.md",
        "README.md:3: links to docs/a.md#frames: no heading #frames",
        "src/lib.rs:2: cites docs/b.md",
        "src/lib.rs:3: cites \"Frames\" in docs/a.md",
        "src/lib.rs:4: cites NOTES.md",
        &format!("src/lib.rs:5: names {beside}"),
    ];
    for e in expect {
        assert!(
            found.iter().any(|f| f.starts_with(e)),
            "`{e}` not reported; reported:\n{}",
            found.join("\n")
        );
    }
    // The beside-the-repository line also cites a missing paper.md; nothing else is wrong.
    assert_eq!(found.len(), expect.len() + 1, "{}", found.join("\n"));
}

#[test]
fn anchors_are_made_as_github_makes_them() {
    assert_eq!(anchor("Site file (TOML)"), "site-file-toml");
    assert_eq!(
        anchor("Soak: inclino bench --soak MINUTES"),
        "soak-inclino-bench---soak-minutes"
    );
    let a = anchors("# X\n## Options\n```\n# not a heading\n```\n## Options\n");
    assert_eq!(
        a.into_iter().collect::<Vec<_>>(),
        ["options", "options-1", "x"]
    );
}
