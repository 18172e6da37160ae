//! Architecture checks on the source text, as rust-analyzer's `tidy` does:
//! the invariants `ARCHITECTURE.md` states about who may use whom, checked
//! mechanically so that the map stays true.
//!
//! - The core (`crates/skinwire-core`, the module `skin` of the others)
//!   depends on nothing but glam, rayon, thiserror and bytemuck, does no
//!   I/O, never prints, and reads one environment variable, in one place.
//! - Each top-level module of the library crates uses only the modules
//!   `ALLOWED` gives it: the table is the diagram in `ARCHITECTURE.md`
//!   ("Which module may use which"), and a change to one is a change to
//!   the other. Cargo keeps the crates' own layering (core ← service ←
//!   tools ← the binary).
//! - No import circles among the files of the core, `rig` and `service`,
//!   counting `lib.rs` and `mod.rs`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Which top-level modules each may use (the binary, `src/main.rs` and
/// `src/cli`, may use any). `skin` is the core crate; the service's
/// modules come next, then the tools'.
const ALLOWED: &[(&str, &[&str])] = &[
    ("skin", &[]),
    ("rig", &["skin"]),
    ("wire", &["skin"]),
    ("pipeline", &["rig", "skin", "wire"]),
    ("refine", &["pipeline", "rig", "skin", "wire"]),
    ("analyze", &["pipeline", "rig", "skin"]),
    ("procedural", &["rig", "skin"]),
    (
        "report",
        &["analyze", "procedural", "pipeline", "rig", "skin"],
    ),
    ("fixtures", &[]),
    ("nats", &[]),
    (
        "deployment",
        &["nats", "rig", "service", "store", "streams"],
    ),
    ("store", &["nats"]),
    ("streams", &["nats"]),
    (
        "service",
        &[
            "analyze", "refine", "pipeline", "rig", "skin", "store", "streams", "wire",
        ],
    ),
    (
        "loadtest",
        &[
            "fixtures",
            "nats",
            "pipeline",
            "procedural",
            "rig",
            "skin",
            "streams",
            "wire",
        ],
    ),
    ("soak", &["fixtures", "loadtest", "wire"]),
    ("bench", &["fixtures", "procedural", "rig", "skin", "wire"]),
];

/// The dependencies the core may name.
const CORE_CRATES: &[&str] = &["glam", "rayon", "thiserror", "bytemuck"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The core crate's sources: the module `skin` of the other crates.
fn core_src() -> PathBuf {
    root().join("crates/skinwire-core/src")
}

/// The library crates whose top-level modules `ALLOWED` names, each
/// with the module its root is (the core is `skin`; the others' roots
/// only gather their modules).
fn library_srcs() -> Vec<(PathBuf, Option<&'static str>)> {
    vec![
        (core_src(), Some("skin")),
        (root().join("crates/skinwire-service/src"), None),
        (root().join("crates/skinwire-tools/src"), None),
    ]
}

/// Every source folder: the library crates' and the binary's.
fn all_srcs() -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = library_srcs().into_iter().map(|(p, _)| p).collect();
    out.push(root().join("src"));
    out
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The code of a file without its comments (doc links name modules the
/// code does not use), string literals and unit-test module.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = String::with_capacity(text.len());
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        // A file's unit tests (`#[cfg(test)] mod … { … }` at the top level)
        // are not its code: they may use what the code may not.
        if line == "#[cfg(test)]" && lines.peek().is_some_and(|l| l.starts_with("mod ")) {
            for l in lines.by_ref() {
                if l == "}" {
                    break;
                }
            }
            continue;
        }
        let mut in_str = false;
        let mut prev = ' ';
        let mut kept = String::new();
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if !in_str && c == '/' && chars.get(i + 1) == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' {
                in_str = !in_str;
            } else if !in_str {
                kept.push(c);
            }
            prev = if prev == '\\' && c == '\\' { ' ' } else { c };
            i += 1;
        }
        out.push_str(&kept);
        out.push('\n');
    }
    out
}

/// Identifiers `x` that appear as `<prefix>x` in `code`, or inside a use
/// list `<prefix>{x, y::z, …}` (each element's first identifier; `self`
/// is left out, as it names the prefix's own module).
fn named_after(code: &str, prefix: &str) -> BTreeSet<String> {
    let ident = |s: &str| -> String {
        s.trim_start()
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find(prefix) {
        let before = rest[..i].chars().last();
        rest = &rest[i + prefix.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        if let Some(list) = rest.strip_prefix('{') {
            // The list's top-level elements, up to its closing brace.
            let (mut depth, mut start) = (0usize, 0usize);
            for (k, c) in list.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => {
                        out.insert(ident(&list[start..k]));
                        break;
                    }
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.insert(ident(&list[start..k]));
                        start = k + 1;
                    }
                    _ => {}
                }
            }
            continue;
        }
        out.insert(ident(rest));
    }
    out.remove("");
    out.remove("self");
    out
}

/// Whether `code` has a path rooted at crate `dep` (`dep::…`, not
/// `x::dep::…` or `x_dep::…`).
fn names_crate(code: &str, dep: &str) -> bool {
    let pat = format!("{dep}::");
    code.match_indices(&pat).any(|(i, _)| {
        !code[..i]
            .chars()
            .last()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':')
    })
}

/// The `[dependencies]` of a Cargo.toml, with `-` as `_`.
fn dependencies(manifest: &Path) -> Vec<String> {
    let toml = std::fs::read_to_string(manifest).unwrap();
    let mut deps = Vec::new();
    let mut inside = false;
    for line in toml.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            inside = line == "[dependencies]";
            continue;
        }
        if inside && let Some((name, _)) = line.split_once('=') {
            let name = name.trim().trim_end_matches(".workspace");
            deps.push(name.replace('-', "_"));
        }
    }
    assert!(
        deps.len() > 2,
        "{}: [dependencies] not found",
        manifest.display()
    );
    deps
}

/// The top-level module a file of a library crate belongs to.
fn top_module(src: &Path, is: Option<&str>, path: &Path) -> String {
    if let Some(name) = is {
        return name.to_owned();
    }
    let rel = path.strip_prefix(src).unwrap();
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// The top-level modules a file of a library crate names: `crate::x`
/// (outside the core, whose `crate::` is itself), `skinwire_core::` (the
/// core) and `skinwire_service::x` / `skinwire_tools::x`.
fn modules_named(code: &str, in_core: bool) -> BTreeSet<String> {
    let mut out = if in_core {
        BTreeSet::new()
    } else {
        named_after(code, "crate::")
    };
    if names_crate(code, "skinwire_core") {
        out.insert("skin".to_owned());
    }
    for krate in ["skinwire_service::", "skinwire_tools::"] {
        out.extend(named_after(code, krate));
    }
    out
}

#[test]
fn the_core_uses_nothing_outside_itself_and_does_no_io() {
    let deps = dependencies(&root().join("crates/skinwire-core/Cargo.toml"));
    let extra: Vec<_> = deps
        .iter()
        .filter(|d| !CORE_CRATES.contains(&d.as_str()))
        .collect();
    assert!(extra.is_empty(), "the core depends on {extra:?}");
    let service = dependencies(&root().join("crates/skinwire-service/Cargo.toml"));
    let mut files = 0;
    for path in rust_files(&core_src()) {
        let code = code(&path);
        let name = path.display();
        files += 1;
        for dep in service
            .iter()
            .filter(|d| !CORE_CRATES.contains(&d.as_str()))
        {
            assert!(!names_crate(&code, dep), "{name} uses the crate {dep}");
        }
        for banned in [
            "std::fs",
            "std::net",
            "std::io",
            "std::process",
            "println!",
            "eprintln!",
            "print!",
            "eprint!",
            "dbg!",
        ] {
            assert!(!code.contains(banned), "{name} uses {banned}");
        }
        let env_reads = code.matches("std::env").count();
        let allowed = usize::from(path.ends_with("src/kernels/mod.rs"));
        assert!(
            env_reads <= allowed,
            "{name} reads the environment ({env_reads}×); only kernels/mod.rs may (SKINWIRE_KERNELS)"
        );
    }
    assert!(files > 20, "only {files} files in the core");
}

#[test]
fn every_module_uses_only_what_the_architecture_allows() {
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut seen = BTreeSet::new();
    for (src, is) in library_srcs() {
        for path in rust_files(&src) {
            if is.is_none() && path == src.join("lib.rs") {
                continue;
            }
            check_uses(&allowed, &mut seen, &src, is, &path);
        }
    }
    let listed: BTreeSet<String> = allowed.keys().map(|k| k.to_string()).collect();
    assert_eq!(seen, listed, "ALLOWED lists a module that does not exist");
}

/// One file's uses against `ALLOWED`.
fn check_uses(
    allowed: &BTreeMap<&str, &[&str]>,
    seen: &mut BTreeSet<String>,
    src: &Path,
    is: Option<&str>,
    path: &Path,
) {
    {
        let top = top_module(src, is, path);
        let may = allowed
            .get(top.as_str())
            .unwrap_or_else(|| panic!("module {top} is not in ALLOWED (and ARCHITECTURE.md)"));
        seen.insert(top.clone());
        for used in modules_named(&code(path), is.is_some()) {
            assert!(
                used == top || may.contains(&used.as_str()),
                "{} (module {top}) uses {used}, which ARCHITECTURE.md does not allow",
                path.display()
            );
        }
    }
}

/// The files (or sub-directories) of the folder `base` and which of their
/// siblings each names (`super::x`, `<prefix>x`). `prefix` is how code
/// names the folder's module (`crate::rig::`, or `crate::` for a crate's
/// root) and `parent` its own file (`mod` or `lib`).
fn sibling_graph(base: &Path, prefix: &str, parent: &str) -> BTreeMap<String, BTreeSet<String>> {
    let base = base.to_path_buf();
    let mut names = BTreeSet::new();
    for e in std::fs::read_dir(&base).unwrap() {
        let p = e.unwrap().path();
        let n = p.file_stem().unwrap().to_string_lossy().to_string();
        if p.is_dir() || p.extension().is_some_and(|x| x == "rs") {
            names.insert(n);
        }
    }
    let mut graph = BTreeMap::new();
    for n in &names {
        let file = base.join(format!("{n}.rs"));
        let files = if file.exists() {
            vec![file]
        } else {
            // A directory module: its own files name their siblings with
            // `super::` too, so only `crate::<dir>::` paths count there.
            rust_files(&base.join(n))
        };
        let mut uses = BTreeSet::new();
        for f in &files {
            let code = code(f);
            let direct = f.parent() == Some(base.as_path());
            let mut named = named_after(&code, prefix);
            // `crate::<dir>::Item` (not a module) is an item of `mod.rs`.
            if n != parent && named.iter().any(|m| !names.contains(m)) {
                named.insert(parent.to_owned());
            }
            if direct {
                let up = named_after(&code, "super::");
                // `super::item` (not a sibling) is an item of `mod.rs`.
                if n != parent && up.iter().any(|m| !names.contains(m) && m != "super") {
                    named.insert(parent.to_owned());
                }
                named.extend(up);
            }
            if n == parent && direct {
                // `mod.rs` names its children bare (`ws::stream`) or with
                // `self::`; a child names it with `super::` and an item.
                for child in &names {
                    if code.contains(&format!("{child}::"))
                        && !named_after(&code, &format!("{child}::")).is_empty()
                    {
                        named.insert(child.clone());
                    }
                }
                named.extend(named_after(&code, "self::"));
            }
            uses.extend(named.into_iter().filter(|m| m != n && names.contains(m)));
        }
        graph.insert(n.clone(), uses);
    }
    graph
}

#[test]
fn no_import_circles_in_any_folder_of_the_crates() {
    let mut circles = Vec::new();
    let mut folders = 0;
    for (src, is) in library_srcs() {
        let mut dirs = vec![src.clone()];
        let mut k = 0;
        while k < dirs.len() {
            for e in std::fs::read_dir(&dirs[k]).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    dirs.push(p);
                }
            }
            k += 1;
        }
        for dir in dirs {
            let rel = dir
                .strip_prefix(&src)
                .unwrap()
                .to_string_lossy()
                .replace('/', "::");
            let (prefix, parent) = match (rel.is_empty(), is) {
                // The core's root: its modules and lib.rs.
                (true, Some(_)) => ("crate::".to_owned(), "lib"),
                // Another crate's root: its top-level modules, whose uses
                // `ALLOWED` checks.
                (true, None) => continue,
                (false, _) => (format!("crate::{rel}::"), "mod"),
            };
            folders += 1;
            let graph = sibling_graph(&dir, &prefix, parent);
            if let Some(c) = circle(&graph) {
                circles.push(format!(
                    "{}: {c}",
                    dir.strip_prefix(root()).unwrap().display()
                ));
            }
        }
    }
    assert!(folders >= 12, "only {folders} folders");
    assert!(circles.is_empty(), "import circles: {circles:#?}");
}

/// A circle of `graph`, as `a → b → a`, if it has one.
fn circle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<String> {
    for start in graph.keys() {
        // Depth-first from `start`: reaching it again is a circle.
        let mut stack: Vec<(String, Vec<String>)> = vec![(start.clone(), vec![start.clone()])];
        let mut done = BTreeSet::new();
        while let Some((at, path)) = stack.pop() {
            for next in &graph[&at] {
                if next == start {
                    return Some(format!("{} → {start}", path.join(" → ")));
                }
                if done.insert(next.clone()) {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    None
}

fn architecture() -> String {
    std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap()
}

/// Whether the map names module `stem` of folder `parent` (relative to
/// its crate's `src`, whose path from the root is `src`): as `` `stem` ``,
/// `` `stem.rs` ``, `parent::stem` or its path.
fn named_in(map: &str, src: &str, parent: &str, stem: &str) -> bool {
    let last = parent.rsplit('/').next().unwrap_or(parent);
    [
        format!("`{stem}`"),
        format!("`{stem}.rs`"),
        format!("{last}::{stem}"),
        if parent.is_empty() {
            format!("{src}/{stem}.rs")
        } else {
            format!("{src}/{parent}/{stem}.rs")
        },
        format!("`{stem}` ("),
    ]
    .iter()
    .any(|n| map.contains(n.as_str()))
}

/// The map names what exists: every module file of every crate and every
/// test file of `tests` is named in `ARCHITECTURE.md`, so a new one
/// enters the map the day it is written.
#[test]
fn the_map_names_every_module_and_test_file() {
    let map = architecture();
    let mut missing = Vec::new();
    for src in all_srcs() {
        let src_rel = src
            .strip_prefix(root())
            .unwrap()
            .to_string_lossy()
            .to_string();
        for f in rust_files(&src) {
            let stem = f.file_stem().unwrap().to_string_lossy().to_string();
            if ["mod", "lib", "main"].contains(&stem.as_str()) {
                continue;
            }
            let parent = f
                .parent()
                .unwrap()
                .strip_prefix(&src)
                .unwrap()
                .to_string_lossy()
                .to_string();
            if !named_in(&map, &src_rel, &parent, &stem) {
                missing.push(f.strip_prefix(root()).unwrap().display().to_string());
            }
        }
    }
    for e in std::fs::read_dir(root().join("tests")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "rs") {
            let stem = p.file_stem().unwrap().to_string_lossy().to_string();
            if !map.contains(&format!("`{stem}`")) {
                missing.push(format!("tests/{stem}.rs"));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md does not name: {missing:?}"
    );
}

/// And every module the map names exists: the first column of a module
/// table under a heading that names a folder (`` ### `crates/x/src/rig/` ``),
/// and every `src/…`, `crates/…` or `tests/…` path it gives.
#[test]
fn every_module_and_path_the_map_names_exists() {
    let map = architecture();
    let mut gone = Vec::new();
    let mut section: Option<PathBuf> = None;
    for line in map.lines() {
        if line.starts_with('#') {
            section = line
                .split('`')
                .nth(1)
                .filter(|p| p.ends_with('/'))
                .map(|p| root().join(p));
        }
        if let (Some(dir), Some(cell)) = (&section, line.strip_prefix("| `")) {
            let name = cell.split('`').next().unwrap_or("");
            let name = name.trim_end_matches(".rs").trim_end_matches('/');
            let exists = dir.join(format!("{name}.rs")).exists() || dir.join(name).is_dir();
            if !(name.contains(' ') || exists) {
                gone.push(format!(
                    "{}{name}",
                    dir.strip_prefix(root()).unwrap().display()
                ));
            }
        }
        for word in line.split(['`', ' ', '(', ')']) {
            let word = word.trim_end_matches([',', '.', ':', ';']);
            let rooted = ["src/", "tests/", "crates/"]
                .iter()
                .any(|r| word.starts_with(r));
            if rooted
                && (word.ends_with(".rs") || word.ends_with(".md"))
                && !root().join(word).exists()
            {
                gone.push(word.to_owned());
            }
        }
    }
    assert!(
        gone.is_empty(),
        "ARCHITECTURE.md names what does not exist: {gone:?}"
    );
}

/// Units a reader can hold: no function of the crates' sources is longer
/// than 150 lines, from its `fn` line to its closing brace (rustfmt's
/// layout: the brace at the `fn`'s own indent).
#[test]
fn no_function_is_longer_than_150_lines() {
    const LIMIT: usize = 150;
    let mut long = Vec::new();
    let mut functions = 0;
    for src in all_srcs() {
        for path in rust_files(&src) {
            let text = std::fs::read_to_string(&path).unwrap();
            let lines: Vec<&str> = text.lines().collect();
            for (i, line) in lines.iter().enumerate() {
                let Some(name) = fn_name(line) else { continue };
                let indent = &line[..line.len() - line.trim_start().len()];
                // The signature ends at its `{` (a body) or `;` (a trait
                // method without one).
                let Some(open) = (i..lines.len()).find(|&j| {
                    let l = lines[j].trim_end();
                    l.ends_with('{') || l.ends_with(';')
                }) else {
                    continue;
                };
                if lines[open].trim_end().ends_with(';') {
                    continue;
                }
                let close = (open + 1..lines.len())
                    .find(|&k| lines[k] == format!("{indent}}}"))
                    .unwrap_or_else(|| {
                        panic!("{}: fn {name} has no closing brace", path.display())
                    });
                functions += 1;
                let n = close - i + 1;
                if n > LIMIT {
                    long.push(format!("{}: fn {name} is {n} lines", path.display()));
                }
            }
        }
    }
    assert!(functions > 1000, "only {functions} functions found");
    assert!(long.is_empty(), "over {LIMIT} lines: {long:#?}");
}

/// The name of the function a line declares (`fn`, with `pub`, `async`,
/// `unsafe`, `const` before it), if it declares one.
fn fn_name(line: &str) -> Option<&str> {
    let mut rest = line.trim_start();
    loop {
        let word = rest.split_whitespace().next()?;
        let keyword = word == "pub"
            || word.starts_with("pub(")
            || ["async", "unsafe", "const", "extern"].contains(&word);
        if !keyword {
            break;
        }
        rest = rest[word.len()..].trim_start();
    }
    let name = rest.strip_prefix("fn ")?;
    let end = name.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
    Some(&name[..end])
}

/// The diagram in `ARCHITECTURE.md` ("Which module may use which") is
/// `ALLOWED`, edge for edge: one `a ──► b, c` per module (two may share a
/// line, apart by spaces), `nothing` for none, the binary left out.
#[test]
fn the_diagram_is_the_allowed_table() {
    let map = architecture();
    let section = map
        .split("## Which module may use which")
        .nth(1)
        .expect("the map has its diagram section");
    let block = section
        .split("```")
        .nth(1)
        .expect("the diagram is a code block");
    let mut drawn: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in block.lines().filter(|l| l.contains('►')) {
        let mut segments = Vec::new();
        let mut rest = line.trim();
        // A second "x ──► …" on the line starts after a run of spaces.
        while let Some(at) = rest.find("   ") {
            let (a, b) = rest.split_at(at);
            segments.push(a.trim());
            rest = b.trim();
        }
        segments.push(rest);
        for seg in segments {
            let (from, to) = seg.split_once("──►").expect("an arrow");
            let from = from.split_whitespace().next().unwrap().to_owned();
            if from == "the" {
                continue; // the binary may use any
            }
            let uses: BTreeSet<String> = to
                .split(',')
                .map(|t| t.split_whitespace().next().unwrap_or("").to_owned())
                .filter(|t| !t.is_empty() && t != "nothing")
                .collect();
            assert!(
                drawn.insert(from.clone(), uses).is_none(),
                "{from} is drawn twice"
            );
        }
    }
    let allowed: BTreeMap<String, BTreeSet<String>> = ALLOWED
        .iter()
        .map(|(m, uses)| (m.to_string(), uses.iter().map(|u| u.to_string()).collect()))
        .collect();
    assert_eq!(
        drawn, allowed,
        "ARCHITECTURE.md's diagram and tidy's ALLOWED differ"
    );
}

/// With `autotests = false`, a test file that is neither a module of
/// `tests/it.rs` nor a `[[test]]` of the manifest is never compiled, and
/// its tests silently never run: every file is exactly one of the two.
#[test]
fn every_test_file_is_in_a_test_binary() {
    let it = std::fs::read_to_string(root().join("tests/it.rs")).unwrap();
    let modules: BTreeSet<String> = it
        .lines()
        .filter_map(|l| l.trim().strip_prefix("mod ")?.strip_suffix(';'))
        .map(str::to_owned)
        .collect();
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let binaries: BTreeSet<String> = manifest
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("path = \"tests/")?
                .strip_suffix(".rs\"")
        })
        .map(str::to_owned)
        .collect();
    assert!(binaries.contains("it"), "tests/it.rs is a [[test]]");
    let mut wrong = Vec::new();
    for e in std::fs::read_dir(root().join("tests")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "rs") {
            continue;
        }
        let stem = p.file_stem().unwrap().to_string_lossy().to_string();
        if stem == "it" {
            continue;
        }
        if modules.contains(&stem) == binaries.contains(&stem) {
            wrong.push(stem);
        }
    }
    assert!(
        wrong.is_empty(),
        "in no test binary, or in two: {wrong:?} (add each to tests/it.rs or a [[test]])"
    );
    assert!(modules.contains("common"), "the helpers are a module of it");
}
