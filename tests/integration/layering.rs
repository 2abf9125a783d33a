//! The library's modules form no cycle (docs/architecture.md, "Where things live and
//! why"): a module uses only modules below it, so each can be read, tested and moved
//! without the ones above it. The binary (src/bin) is above all of them and not scanned.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::common::repo;

/// The library's top-level module of a file under `src/` (`live/modbus/config.rs` ->
/// `live`), `None` for the crate root and the binary.
fn module_of(relative: &Path) -> Option<String> {
    let first = relative.components().next()?.as_os_str().to_str()?;
    if first == "bin" || first == "lib.rs" {
        return None;
    }
    Some(first.trim_end_matches(".rs").to_string())
}

/// `crate::<name>` paths in the code before its `#[cfg(test)]` part.
fn uses(text: &str) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut out = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        let name: String = code[i + 7..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.insert(name);
        }
    }
    out
}

fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let Some(module) = module_of(path.strip_prefix(src).unwrap()) else {
                continue;
            };
            let text = std::fs::read_to_string(&path).unwrap();
            let used: Vec<String> = uses(&text).into_iter().filter(|u| *u != module).collect();
            graph.entry(module).or_default().extend(used);
        }
    }
    graph
}

/// A cycle through the graph, as the modules on it, if there is one.
fn cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // Depth-first, colouring: a module met again while on the path closes a cycle.
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == n) {
            let mut c = path[at..].to_vec();
            c.push(n.to_string());
            return Some(c);
        }
        if done.contains(n) {
            return None;
        }
        path.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(n.to_string());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

#[test]
fn the_library_modules_form_no_cycle() {
    let g = graph(&repo().join("src"));
    assert!(g.len() > 10, "the library's modules were found: {g:?}");
    assert!(
        g["live"].contains("pipeline"),
        "uses are read: {:?}",
        g["live"]
    );
    if let Some(c) = cycle(&g) {
        panic!("a cycle among the library's modules: {}", c.join(" -> "));
    }
}

#[test]
fn the_checker_finds_a_cycle() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    assert_eq!(cycle(&g), None);
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(cycle(&g).unwrap(), ["a", "b", "c", "a"]);
    assert_eq!(
        uses("use crate::site::Site;\nfn f() { crate::table::x() }\n#[cfg(test)]\nuse crate::sim;"),
        BTreeSet::from(["site".to_string(), "table".to_string()])
    );
}

/// The string literals of Rust code, comments skipped (raw strings, escapes and char
/// literals are read as the compiler reads them; escapes are kept as written).
fn string_literals(code: &str) -> Vec<String> {
    let t = code.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < t.len() {
        let rest = &code[i..];
        if rest.starts_with("//") {
            i += rest.find('\n').unwrap_or(rest.len());
        } else if rest.starts_with("/*") {
            i += rest.find("*/").map_or(rest.len(), |e| e + 2);
        } else if t[i] == b'r'
            && (rest.starts_with("r\"") || rest.starts_with("r#"))
            && (i == 0 || !(t[i - 1].is_ascii_alphanumeric() || t[i - 1] == b'_'))
        {
            let hashes = rest[1..].bytes().take_while(|b| *b == b'#').count();
            if rest.as_bytes().get(1 + hashes) != Some(&b'"') {
                i += 1;
                continue;
            }
            let body = &rest[2 + hashes..];
            let end = body
                .find(&format!("\"{}", "#".repeat(hashes)))
                .unwrap_or(body.len());
            out.push(body[..end].to_string());
            i += 2 + hashes + end + 1 + hashes;
        } else if t[i] == b'"' {
            let mut j = i + 1;
            while j < t.len() && t[j] != b'"' {
                j += if t[j] == b'\\' { 2 } else { 1 };
            }
            out.push(code[i + 1..j.min(t.len())].to_string());
            i = j + 1;
        } else if t[i] == b'\'' && t.get(i + 1) == Some(&b'\\') {
            // '\'' or '\u{..}': to the closing quote after the escaped character.
            i += 3 + rest[3..].find('\'').unwrap_or(0) + 1;
        } else if t[i] == b'\'' && t.get(i + 2) == Some(&b'\'') {
            i += 3;
        } else {
            i += 1;
        }
    }
    out
}

/// The stage type names `code` (before its `#[cfg(test)]` part) names in a string: a
/// literal that is the name, or has it in backticks or quotes (`type = \"x\"`).
fn named_stages(code: &str, types: &[&str]) -> Vec<String> {
    let code = code.split("#[cfg(test)]").next().unwrap_or("");
    let mut out = Vec::new();
    for lit in string_literals(code) {
        for t in types {
            let quoted = [format!("`{t}`"), format!("\\\"{t}\\\""), format!("'{t}'")];
            if lit == *t || quoted.iter().any(|q| lit.contains(q.as_str())) {
                out.push(format!("{t} in {lit:?}"));
            }
        }
    }
    out
}

/// The runtime knows stages by what they declare they read and write
/// (`StagePlugin::ACCESS`, docs/architecture.md), not by name: its files that build and
/// order the stages, decide the results' columns and warn about a site name no stage type
/// and use no stage's crate but the registry.
/// (Stage-specific prose elsewhere, the binary's commands and `external.rs`, which is a
/// stage, are not scanned.)
#[test]
fn the_runtime_names_no_stage_type() {
    let registry = inclino::registry::Registry::builtin();
    let types = registry.types();
    assert!(types.len() >= 10, "{types:?}");
    let src = repo().join("src");
    let mut files: Vec<std::path::PathBuf> = [
        "pipeline.rs",
        "offline.rs",
        "site.rs",
        "registry.rs",
        "results_csv.rs",
        "convert.rs",
    ]
    .iter()
    .map(|f| src.join(f))
    .collect();
    for entry in std::fs::read_dir(src.join("live")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
    let mut found = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).unwrap();
        for hit in named_stages(&text, &types) {
            found.push(format!("{}: {hit}", path.display()));
        }
        // Nor by their crates' items (`<inclino_x::XStage as StagePlugin>::TYPE`): only
        // the registry lists the built-in stages.
        if !path.ends_with("registry.rs") {
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            for t in &types {
                if code.contains(&format!("inclino_{t}::")) {
                    found.push(format!("{}: uses the crate of `{t}`", path.display()));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "stage types named in the runtime:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_checker_finds_a_stage_named_in_a_string() {
    let types = ["misalignment", "tilt_rate"];
    let found = |code: &str| named_stages(code, &types);
    assert_eq!(found("fn f() -> bool { t == \"misalignment\" }").len(), 1);
    assert_eq!(
        found("fn f() { w(\"there is no `tilt_rate` stage\") }").len(),
        1
    );
    assert_eq!(
        found("const S: &str = r#\"type = \\\"misalignment\\\"\"#;").len(),
        1
    );
    assert_eq!(
        found("const S: &str = \"type = \\\"misalignment\\\"\";").len(),
        1
    );
    // Prose, comments, char literals and the tests are not names.
    assert!(found("fn f() { w(\"a misalignment of the axes\") }").is_empty());
    assert!(found("// \"misalignment\"\nfn f() -> char { '\"' }").is_empty());
    assert!(found("fn f() -> char { '\\'' } const S: &str = \"ok\";").is_empty());
    assert!(found("fn f() {}\n#[cfg(test)]\nconst S: &str = \"misalignment\";").is_empty());
    assert_eq!(
        string_literals("let a = '\"'; let b = \"x\\\"y\"; let c = r\"z\";"),
        ["x\\\"y", "z"]
    );
}

/// The names a crate root makes public: its `pub mod`s, the names its `pub use`s bring
/// in (`x::*` as written, `a as b` as `b`), and the items it defines `pub`. Code after
/// `#[cfg(test)]` and comments are left out.
fn root_public_names(lib_rs: &str) -> BTreeSet<String> {
    let code: String = lib_rs
        .split("#[cfg(test)]")
        .next()
        .unwrap_or("")
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let mut names = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.trim()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    for (i, _) in code.match_indices("\npub ") {
        let rest = &code[i + 5..];
        let (kind, after) = rest.split_once(' ').unwrap_or((rest, ""));
        match kind {
            "use" => {
                let stmt = after.split(';').next().unwrap_or("");
                let stmt: String = stmt.split_whitespace().collect::<Vec<_>>().join(" ");
                if let Some((_, list)) = stmt.split_once('{') {
                    for n in list.trim_end_matches('}').split(',') {
                        if !n.trim().is_empty() {
                            names.insert(n.trim().to_string());
                        }
                    }
                } else if let Some((_, alias)) = stmt.split_once(" as ") {
                    names.insert(alias.trim().to_string());
                } else if stmt.ends_with("::*") {
                    names.insert(stmt);
                } else {
                    names.insert(stmt.rsplit("::").next().unwrap_or("").to_string());
                }
            }
            "mod" | "struct" | "enum" | "fn" | "const" | "static" | "type" | "trait" => {
                names.insert(ident(after));
            }
            _ => {}
        }
    }
    names
}

/// The names the crate documentation's "## Public API" list gives: in each bullet, the
/// backquoted names before its first `: `.
fn listed_public_names(lib_rs: &str) -> Option<BTreeSet<String>> {
    let doc: Vec<&str> = lib_rs
        .lines()
        .take_while(|l| l.starts_with("//!"))
        .map(|l| l.trim_start_matches("//!").trim())
        .collect();
    let start = doc.iter().position(|l| *l == "## Public API")?;
    let mut bullets: Vec<String> = Vec::new();
    for l in &doc[start + 1..] {
        if l.starts_with("## ") {
            break;
        }
        if let Some(b) = l.strip_prefix("- ") {
            bullets.push(b.to_string());
        } else if let Some(last) = bullets.last_mut()
            && !l.is_empty()
        {
            last.push(' ');
            last.push_str(l);
        }
    }
    let mut names = BTreeSet::new();
    for b in bullets {
        let head = b.split(": ").next().unwrap_or("");
        for (k, part) in head.split('`').enumerate() {
            if k % 2 == 1 {
                names.insert(part.to_string());
            }
        }
    }
    Some(names)
}

/// Every crate's documentation lists what its root makes public, no more and no less
/// (docs/architecture.md, "Where things live and why"): a new public item is a choice the
/// list records.
#[test]
fn every_crate_lists_its_public_api() {
    let root = repo();
    let mut libs = vec![root.join("src/lib.rs")];
    for entry in std::fs::read_dir(root.join("plugins")).unwrap() {
        let lib = entry.unwrap().path().join("src/lib.rs");
        if lib.exists() {
            libs.push(lib);
        }
    }
    assert!(libs.len() >= 15, "{libs:?}");
    let mut problems = Vec::new();
    for lib in &libs {
        let text = std::fs::read_to_string(lib).unwrap();
        let public = root_public_names(&text);
        let Some(listed) = listed_public_names(&text) else {
            problems.push(format!("{}: no \"## Public API\" list", lib.display()));
            continue;
        };
        let unlisted: Vec<_> = public.difference(&listed).collect();
        let stale: Vec<_> = listed.difference(&public).collect();
        if !unlisted.is_empty() || !stale.is_empty() {
            problems.push(format!(
                "{}: public but not listed {unlisted:?}; listed but not public {stale:?}",
                lib.display()
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_api_list_check_sees_an_unlisted_item() {
    let text = "//! A crate.\n//!\n//! ## Public API\n//!\n//! - `a`, `B`: things.\n\npub mod a;\npub use a::{B, C};\npub fn d() {}\n";
    let public = root_public_names(text);
    assert_eq!(
        public,
        ["B", "C", "a", "d"].map(String::from).into_iter().collect()
    );
    let listed = listed_public_names(text).unwrap();
    assert_eq!(listed, ["B", "a"].map(String::from).into_iter().collect());
}
