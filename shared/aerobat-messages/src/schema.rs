//! A small parser for the ROS 2 `.msg` texts of [`crate::TOPICS`] and the CDR layout they
//! imply. Only what fixed-size payloads need: primitive types, fixed arrays `T[N]`,
//! nested `package/Type` definitions after `====` / `MSG: package/Type` separators, and
//! `#` comments. Strings, unbounded or bounded arrays, constants and default values are
//! refused: a fixed-size payload has none.
//!
//! **CDR layout** (plain little-endian CDR, as in ROS 2): every primitive is aligned to
//! its own size (at most 8) relative to the first byte after the 4-byte encapsulation
//! header; fixed arrays have no length prefix; nested structs add no alignment or
//! padding of their own. So a `#[repr(C)]` struct matches its schema exactly when each
//! field sits where this layout puts it and there is no implicit padding, which the
//! tests check for every topic.

use std::fmt;

/// One field line: `type[len] name`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaField {
    /// Element type: a primitive (`float64`) or a nested type (`aerobat_msgs/Header`).
    pub element: String,
    /// `Some(N)` for a fixed array `T[N]`.
    pub array_len: Option<usize>,
    /// Field name.
    pub name: String,
}

impl SchemaField {
    /// The type as written (`float64[3]`).
    pub fn type_text(&self) -> String {
        match self.array_len {
            Some(n) => format!("{}[{n}]", self.element),
            None => self.element.clone(),
        }
    }
}

/// One message definition (the main one or a nested `MSG:` section).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MsgDef {
    /// `package/Type` of a nested definition; empty for the main one.
    pub name: String,
    /// Fields in order.
    pub fields: Vec<SchemaField>,
}

/// A parsed schema.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schema {
    /// The main definition.
    pub main: MsgDef,
    /// Nested definitions, in the order they appear.
    pub deps: Vec<MsgDef>,
}

/// A field placed by the CDR layout.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlacedField {
    /// Field name.
    pub name: String,
    /// Type as written (`float64[3]`, `aerobat_msgs/Header`).
    pub ros_type: String,
    /// Offset of its first byte after the encapsulation header.
    pub offset: usize,
    /// Bytes it spans.
    pub size: usize,
}

/// A schema that cannot be parsed or laid out.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaError {
    /// 1-based line (0 when not tied to a line).
    pub line: usize,
    /// What is wrong.
    pub what: String,
}

impl fmt::Display for SchemaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "schema line {}: {}", self.line, self.what)
    }
}

impl std::error::Error for SchemaError {}

fn err(line: usize, what: impl Into<String>) -> SchemaError {
    SchemaError {
        line,
        what: what.into(),
    }
}

/// Size in bytes of a primitive ROS 2 type, `None` for anything else.
pub fn primitive_size(t: &str) -> Option<usize> {
    Some(match t {
        "float64" | "int64" | "uint64" => 8,
        "float32" | "int32" | "uint32" => 4,
        "int16" | "uint16" => 2,
        "int8" | "uint8" | "byte" | "char" | "bool" => 1,
        _ => return None,
    })
}

fn valid_name(n: &str) -> bool {
    let mut c = n.chars();
    matches!(c.next(), Some('a'..='z'))
        && n.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !n.contains("__")
        && !n.ends_with('_')
}

/// Parse a `.msg` text with nested definitions.
pub fn parse(text: &str) -> Result<Schema, SchemaError> {
    let mut defs = vec![MsgDef {
        name: String::new(),
        fields: vec![],
    }];
    let mut expect_msg_line = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if line.len() >= 3 && line.chars().all(|c| c == '=') {
            expect_msg_line = true;
            continue;
        }
        if expect_msg_line {
            let name = line
                .strip_prefix("MSG:")
                .ok_or_else(|| err(line_no, "expected `MSG: package/Type` after a separator"))?
                .trim();
            if name.is_empty() {
                return Err(err(line_no, "empty MSG name"));
            }
            defs.push(MsgDef {
                name: name.to_string(),
                fields: vec![],
            });
            expect_msg_line = false;
            continue;
        }
        let mut parts = line.split_whitespace();
        if parts.clone().skip(1).any(|p| p.contains('=')) {
            return Err(err(line_no, "constants are not used in fixed-size payloads"));
        }
        let (ty, name) = match (parts.next(), parts.next(), parts.next()) {
            (Some(t), Some(n), None) => (t, n),
            _ => return Err(err(line_no, format!("expected `type name`, found `{line}`"))),
        };
        if !valid_name(name) {
            return Err(err(line_no, format!("invalid field name `{name}`")));
        }
        let (element, array_len) = match ty.find('[') {
            None => (ty.to_string(), None),
            Some(open) => {
                let inner = ty[open + 1..]
                    .strip_suffix(']')
                    .ok_or_else(|| err(line_no, format!("malformed array type `{ty}`")))?;
                let n: usize = inner.parse().map_err(|_| {
                    err(
                        line_no,
                        format!("`{ty}`: only fixed arrays `T[N]` are fixed-size"),
                    )
                })?;
                (ty[..open].to_string(), Some(n))
            }
        };
        if element == "string" || element == "wstring" || element.starts_with("string<") {
            return Err(err(line_no, "strings are not fixed-size"));
        }
        if primitive_size(&element).is_none() && !element.contains('/') {
            return Err(err(line_no, format!("unknown type `{element}`")));
        }
        let def = defs.last_mut().expect("at least the main definition");
        if def.fields.iter().any(|f| f.name == name) {
            return Err(err(line_no, format!("duplicate field `{name}`")));
        }
        def.fields.push(SchemaField {
            element,
            array_len,
            name: name.to_string(),
        });
    }
    if expect_msg_line {
        return Err(err(0, "separator without a MSG line"));
    }
    let main = defs.remove(0);
    Ok(Schema { main, deps: defs })
}

impl Schema {
    /// A nested definition by `package/Type` (also accepts `package/msg/Type`).
    pub fn dep(&self, name: &str) -> Option<&MsgDef> {
        let short = name.replace("/msg/", "/");
        self.deps.iter().find(|d| d.name == short || d.name == name)
    }

    /// Place `def`'s fields starting at `offset` (CDR rules); returns the end offset.
    fn place(
        &self,
        def: &MsgDef,
        mut offset: usize,
        depth: usize,
        out: Option<&mut Vec<PlacedField>>,
    ) -> Result<usize, SchemaError> {
        if depth > 16 {
            return Err(err(0, "nesting too deep (recursive definition?)"));
        }
        let mut out = out;
        for f in &def.fields {
            let count = f.array_len.unwrap_or(1);
            let start;
            if let Some(sz) = primitive_size(&f.element) {
                offset = offset.next_multiple_of(sz.min(8));
                start = offset;
                offset += sz * count;
            } else {
                let sub = self
                    .dep(&f.element)
                    .ok_or_else(|| err(0, format!("no definition of `{}`", f.element)))?;
                // The first element's first primitive decides where the field starts.
                let mut first = None;
                for _ in 0..count {
                    let before = offset;
                    offset = self.place(sub, offset, depth + 1, None)?;
                    if first.is_none() {
                        first = Some(self.first_offset(sub, before, depth + 1)?);
                    }
                }
                start = first.unwrap_or(offset);
            }
            if let Some(v) = out.as_deref_mut() {
                v.push(PlacedField {
                    name: f.name.clone(),
                    ros_type: f.type_text(),
                    offset: start,
                    size: offset - start,
                });
            }
        }
        Ok(offset)
    }

    fn first_offset(&self, def: &MsgDef, offset: usize, depth: usize) -> Result<usize, SchemaError> {
        if depth > 16 {
            return Err(err(0, "nesting too deep (recursive definition?)"));
        }
        match def.fields.first() {
            None => Ok(offset),
            Some(f) => match primitive_size(&f.element) {
                Some(sz) => Ok(offset.next_multiple_of(sz.min(8))),
                None => {
                    let sub = self
                        .dep(&f.element)
                        .ok_or_else(|| err(0, format!("no definition of `{}`", f.element)))?;
                    self.first_offset(sub, offset, depth + 1)
                }
            },
        }
    }

    /// The top-level fields of the main definition placed by the CDR layout.
    pub fn layout(&self) -> Result<Vec<PlacedField>, SchemaError> {
        let mut v = vec![];
        self.place(&self.main, 0, 0, Some(&mut v))?;
        Ok(v)
    }

    /// The fields of a nested definition placed from offset 0.
    pub fn layout_of(&self, name: &str) -> Result<Vec<PlacedField>, SchemaError> {
        let def = self
            .dep(name)
            .ok_or_else(|| err(0, format!("no definition of `{name}`")))?;
        let mut v = vec![];
        self.place(def, 0, 0, Some(&mut v))?;
        Ok(v)
    }

    /// Bytes of the main definition in CDR (after the encapsulation header).
    pub fn cdr_size(&self) -> Result<usize, SchemaError> {
        self.place(&self.main, 0, 0, None)
    }
}
