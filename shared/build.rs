//! Generates `ctc_samples.h`, the C (and C++) declaration of the
//! loop's samples, from the Rust types in `src/sample.rs` and the capacities
//! in `src/capacity.rs`: a small reader of those two files, not cbindgen
//! (which would add syn, serde_json and a dozen more crates to every build
//! for two flat structs). It reads what those files hold: `pub const NAME:
//! usize = N;`, `#[repr(u32)]` enums with explicit codes, and `#[repr(C)]`
//! structs with a `#[type_name("...")]` whose fields are u64, u32, f64 or
//! `[f64; CONST]`; anything else stops the build naming the field. The
//! header goes to `$OUT_DIR/ctc_samples.h` only (what `ctc_shared::sample::C_HEADER`
//! holds): a build never writes into the source tree. The repository's copy,
//! `include/ctc_samples.h`, is written by `ctc header > include/ctc_samples.h`;
//! `tests/tests/c_header.rs` fails when it differs from this build's, and
//! compiles it with the system C compiler, comparing every size and offset
//! with the Rust layout.

use std::fmt::Write as _;
use std::path::PathBuf;

struct Field {
    doc: Vec<String>,
    name: String,
    c_type: &'static str,
    /// Element count of an array field.
    array: Option<String>,
    size: usize,
}

struct Struct {
    doc: Vec<String>,
    name: String,
    type_name: String,
    fields: Vec<Field>,
}

struct Enum {
    doc: Vec<String>,
    name: String,
    variants: Vec<(Vec<String>, String, u32)>,
}

fn fail(file: &str, line: usize, what: &str) -> ! {
    panic!("shared/build.rs: {file}:{}: {what}", line + 1)
}

fn doc_line(line: &str) -> Option<String> {
    line.trim()
        .strip_prefix("///")
        .map(|d| d.trim().replace("*/", "* /"))
}

fn constants(text: &str) -> Vec<(String, usize)> {
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("pub const "))
        .filter_map(|rest| {
            let (name, value) = rest.split_once(": usize = ")?;
            Some((
                name.trim().to_string(),
                value.trim_end_matches(';').trim().parse().ok()?,
            ))
        })
        .collect()
}

fn screaming(name: &str) -> String {
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

/// The `#[repr(u32)]` enums and `#[repr(C)]` structs of sample.rs.
fn items(text: &str, consts: &[(String, usize)]) -> (Vec<Enum>, Vec<Struct>) {
    const FILE: &str = "shared/src/sample.rs";
    let lines: Vec<&str> = text.lines().collect();
    let (mut enums, mut structs) = (Vec::new(), Vec::new());
    let mut doc = Vec::new();
    let mut repr = "";
    let mut type_name = None;
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim();
        if let Some(d) = doc_line(line) {
            doc.push(d);
        } else if line == "#[repr(u32)]" {
            repr = "u32";
        } else if line == "#[repr(C)]" {
            repr = "C";
        } else if let Some(name) = line.strip_prefix("#[type_name(\"") {
            type_name = Some(name.trim_end_matches("\")]").to_string());
        } else if line.starts_with("#[") {
        } else if let Some(rest) = line.strip_prefix("pub enum ") {
            let name = rest.trim_end_matches(" {").to_string();
            let mut variants = Vec::new();
            let mut vdoc = Vec::new();
            i += 1;
            while lines[i].trim() != "}" {
                let l = lines[i].trim();
                if let Some(d) = doc_line(l) {
                    vdoc.push(d);
                } else if let Some((v, code)) = l.trim_end_matches(',').split_once(" = ") {
                    let code = code
                        .parse()
                        .unwrap_or_else(|_| fail(FILE, i, "an enum code must be a number"));
                    variants.push((std::mem::take(&mut vdoc), v.to_string(), code));
                } else if !l.is_empty() {
                    fail(
                        FILE,
                        i,
                        "every variant needs an explicit code (`Name = 0,`)",
                    );
                }
                i += 1;
            }
            if repr == "u32" {
                enums.push(Enum {
                    doc: std::mem::take(&mut doc),
                    name,
                    variants,
                });
            }
            repr = "";
        } else if let Some(rest) = line.strip_prefix("pub struct ") {
            let name = rest.trim_end_matches(" {").to_string();
            let mut fields = Vec::new();
            let mut fdoc = Vec::new();
            i += 1;
            while lines[i].trim() != "}" {
                let l = lines[i].trim();
                if let Some(d) = doc_line(l) {
                    fdoc.push(d);
                } else if let Some(rest) = l.strip_prefix("pub ") {
                    let (fname, ty) = rest
                        .trim_end_matches(',')
                        .split_once(": ")
                        .unwrap_or_else(|| fail(FILE, i, "a field is `pub name: type,`"));
                    let scalar = |t: &str| match t {
                        "u64" => Some(("uint64_t", 8)),
                        "u32" => Some(("uint32_t", 4)),
                        "f64" => Some(("double", 8)),
                        _ => None,
                    };
                    let (c_type, size, array) = if let Some(inner) =
                        ty.strip_prefix('[').and_then(|t| t.strip_suffix(']'))
                    {
                        let (elem, count) = inner
                            .split_once("; ")
                            .unwrap_or_else(|| fail(FILE, i, "an array is `[type; CONST]`"));
                        let (c_type, size) = scalar(elem).unwrap_or_else(|| {
                            fail(FILE, i, &format!("field `{fname}`: no C type for `{elem}`"))
                        });
                        let n = consts
                            .iter()
                            .find(|(c, _)| c == count)
                            .map(|(_, v)| *v)
                            .unwrap_or_else(|| {
                                fail(FILE, i, &format!("`{count}` is not in capacity.rs"))
                            });
                        (c_type, size * n, Some(format!("CTC_{count}")))
                    } else {
                        let (c_type, size) = scalar(ty).unwrap_or_else(|| {
                            fail(FILE, i, &format!("field `{fname}`: no C type for `{ty}`"))
                        });
                        (c_type, size, None)
                    };
                    fields.push(Field {
                        doc: std::mem::take(&mut fdoc),
                        name: fname.to_string(),
                        c_type,
                        array,
                        size,
                    });
                } else if !l.is_empty() {
                    fail(FILE, i, "unexpected line in a #[repr(C)] struct");
                }
                i += 1;
            }
            if repr == "C" {
                let type_name = type_name
                    .take()
                    .unwrap_or_else(|| fail(FILE, i, "a sample needs #[type_name(\"...\")]"));
                structs.push(Struct {
                    doc: std::mem::take(&mut doc),
                    name,
                    type_name,
                    fields,
                });
            }
            repr = "";
        } else {
            doc.clear();
        }
        i += 1;
    }
    (enums, structs)
}

fn comment(out: &mut String, indent: &str, doc: &[String]) {
    match doc {
        [] => {}
        [one] => writeln!(out, "{indent}/* {one} */").unwrap(),
        lines => {
            writeln!(out, "{indent}/*").unwrap();
            for l in lines {
                writeln!(out, "{indent} * {l}").unwrap();
            }
            writeln!(out, "{indent} */").unwrap();
        }
    }
}

fn header(consts: &[(String, usize)], enums: &[Enum], structs: &[Struct]) -> String {
    let mut h = String::new();
    h.push_str(
        "/*\n * ctc_samples.h: the samples of a ctc control loop, for plant drivers in C\n \
         * and C++ on iceoryx2's C/C++ bindings.\n *\n \
         * Generated by shared/build.rs from shared/src/sample.rs and\n \
         * shared/src/capacity.rs at build time, written here by `ctc header`: do not\n \
         * edit. The layout is the Rust types' (#[repr(C)], no padding);\n \
         * tests/tests/c_header.rs compiles this file with the system C compiler and\n \
         * compares every size and offset.\n *\n \
         * A publish-subscribe service carrying a sample must register its iceoryx2\n \
         * type name (CTC_*_TYPE_NAME; in C++ the IOX2_TYPE_NAME member), its size\n \
         * and alignment, and a user header of type \"()\" with size 0, alignment 1.\n */\n\n\
         #ifndef CTC_SAMPLES_H\n#define CTC_SAMPLES_H\n\n#include <stdint.h>\n\n",
    );
    for (name, value) in consts {
        writeln!(h, "#define CTC_{name} {value}").unwrap();
    }
    h.push('\n');
    for e in enums {
        comment(&mut h, "", &e.doc);
        let prefix = format!("CTC_{}", screaming(&e.name));
        writeln!(h, "enum Ctc{} {{", e.name).unwrap();
        for (doc, variant, code) in &e.variants {
            comment(&mut h, "    ", doc);
            writeln!(h, "    {prefix}_{} = {code},", screaming(variant)).unwrap();
        }
        h.push_str("};\n\n");
    }
    for s in structs {
        let upper = screaming(&s.name);
        let size: usize = s.fields.iter().map(|f| f.size).sum();
        writeln!(h, "#define CTC_{upper}_TYPE_NAME \"{}\"", s.type_name).unwrap();
        writeln!(h, "#define CTC_{upper}_SIZE {size}").unwrap();
        comment(&mut h, "", &s.doc);
        writeln!(h, "typedef struct Ctc{} {{", s.name).unwrap();
        for f in &s.fields {
            comment(&mut h, "    ", &f.doc);
            match &f.array {
                Some(n) => writeln!(h, "    {} {}[{n}];", f.c_type, f.name).unwrap(),
                None => writeln!(h, "    {} {};", f.c_type, f.name).unwrap(),
            }
        }
        h.push_str("#ifdef __cplusplus\n");
        writeln!(
            h,
            "    static constexpr const char* IOX2_TYPE_NAME = CTC_{upper}_TYPE_NAME;"
        )
        .unwrap();
        h.push_str("#endif\n");
        writeln!(h, "}} Ctc{};\n", s.name).unwrap();
    }
    h.push_str("#ifdef __cplusplus\n#define CTC_STATIC_ASSERT static_assert\n#else\n#define CTC_STATIC_ASSERT _Static_assert\n#endif\n");
    for s in structs {
        let upper = screaming(&s.name);
        writeln!(
            h,
            "CTC_STATIC_ASSERT(sizeof(Ctc{0}) == CTC_{upper}_SIZE, \"Ctc{0} has padding: not the Rust layout\");",
            s.name
        )
        .unwrap();
    }
    h.push_str("\n#endif /* CTC_SAMPLES_H */\n");
    h
}

fn main() {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let read = |file: &str| {
        let path = dir.join(file);
        println!("cargo:rerun-if-changed={}", path.display());
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    };
    let consts = constants(&read("src/capacity.rs"));
    let (enums, structs) = items(&read("src/sample.rs"), &consts);
    assert!(
        structs.len() == 2 && enums.len() == 2,
        "shared/build.rs: expected the two samples and their two status enums in sample.rs"
    );
    let text = header(&consts, &enums, &structs);
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets it"));
    std::fs::write(out.join("ctc_samples.h"), &text).expect("OUT_DIR is writable");
}
