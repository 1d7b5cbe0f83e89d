//! Mutations of valid files. Generic ones work on bytes (flips, truncations, splices, extreme
//! words); structure-aware ones know where a format keeps its counts, numbers and references
//! (binary header fields, text tokens and lines, JSON values) so that a mutated input gets past
//! the first check and reaches the code behind it. Every mutation appends a line to the log that
//! says what it did, for the report of a failing input.

use serde_json::Value;

use super::rng::Rng;

pub type Log = Vec<String>;

/// Integers that break counts and indices: 0, 1, the edges of the 8-, 16- and 32-bit ranges,
/// 2^53 (the last integer a JSON reader keeps exactly) and negative values.
pub const EXTREME_INTS: &[i64] = &[
    0,
    1,
    2,
    3,
    127,
    128,
    255,
    256,
    65535,
    65536,
    i32::MAX as i64,
    i32::MAX as i64 + 1,
    u32::MAX as i64,
    u32::MAX as i64 + 1,
    1 << 53,
    -1,
    -2,
    i32::MIN as i64,
];

/// Floats that break sizes, rates and coordinates.
pub const EXTREME_F32: &[f32] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1e-45,
    1e30,
    -1e30,
    1e8,
];

/// Numbers as text: the integer extremes, overflowing and malformed forms, non-finite spellings.
pub const EXTREME_NUMBER_TEXT: &[&str] = &[
    "0", "-0", "1", "-1", "2", "3", "7", "2147483647", "2147483648", "-2147483648", "-2147483649", "4294967295",
    "4294967296", "18446744073709551615", "18446744073709551616", "99999999999999999999999999", "1e39", "-1e39",
    "1e308", "1e309", "-1e309", "nan", "NaN", "inf", "-inf", "infinity", "0.5", "1e-46", "0x1F", "+1", "1.", "-.5",
    "1e", "--1", "1,5", "",
];

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Endian {
    Little,
    Big,
}

fn word_bytes(value: u32, endian: Endian) -> [u8; 4] {
    match endian {
        Endian::Little => value.to_le_bytes(),
        Endian::Big => value.to_be_bytes(),
    }
}

fn word_at(data: &[u8], at: usize, endian: Endian) -> u32 {
    let w = [data[at], data[at + 1], data[at + 2], data[at + 3]];
    match endian {
        Endian::Little => u32::from_le_bytes(w),
        Endian::Big => u32::from_be_bytes(w),
    }
}

/// A range inside `len` bytes: mostly short, sometimes up to half of the data.
fn some_range(rng: &mut Rng, len: usize) -> (usize, usize) {
    let start = rng.below(len);
    let longest = if rng.chance(0.7) { 16 } else { len / 2 + 1 };
    let n = 1 + rng.below(longest.min(len - start));
    (start, n)
}

/// One generic mutation of `data`: a bit flip, a byte set to an edge value, a truncation, a range
/// deleted or duplicated, a splice of bytes from `donors` (the other valid files), a 4-byte word
/// set to an extreme integer or float, or random bytes inserted.
pub fn mutate_bytes(rng: &mut Rng, data: &mut Vec<u8>, donors: &[&[u8]], endian: Endian, log: &mut Log) {
    if data.is_empty() {
        let n = 1 + rng.below(16);
        data.extend((0..n).map(|_| rng.next_u64() as u8));
        log.push(format!("bytes: {n} random bytes into the empty file"));
        return;
    }
    let len = data.len();
    match rng.below(10) {
        0 | 1 => {
            let (at, bit) = (rng.below(len), rng.below(8));
            data[at] ^= 1 << bit;
            log.push(format!("bytes: flip bit {bit} of byte {at}"));
        }
        2 => {
            let at = rng.below(len);
            let value = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, b'\n', b'\r', b' ', b'-', b'9', b'{', b'"', b'/', 0xc3]);
            data[at] = value;
            log.push(format!("bytes: byte {at} = {value:#04x}"));
        }
        3 => {
            let keep = match rng.below(3) {
                0 => rng.below(len.min(64)),
                1 => len - 1 - rng.below(len.min(64)),
                _ => rng.below(len),
            };
            data.truncate(keep);
            log.push(format!("bytes: truncate to {keep} of {len} bytes"));
        }
        4 => {
            let (at, n) = some_range(rng, len);
            data.drain(at..at + n);
            log.push(format!("bytes: delete {n} bytes at {at}"));
        }
        5 => {
            let (from, n) = some_range(rng, len);
            let copy = data[from..from + n].to_vec();
            let to = rng.below(len + 1);
            data.splice(to..to, copy);
            log.push(format!("bytes: duplicate {n} bytes from {from} at {to}"));
        }
        6 => {
            let donor = *rng.pick(donors);
            if donor.is_empty() {
                return;
            }
            let (from, n) = some_range(rng, donor.len());
            let to = rng.below(len + 1);
            if rng.chance(0.5) {
                data.splice(to..to, donor[from..from + n].iter().copied());
                log.push(format!("bytes: splice {n} bytes of a donor (from {from}) in at {to}"));
            } else {
                let end = (to + n).min(len);
                data.splice(to..end, donor[from..from + n].iter().copied());
                log.push(format!("bytes: overwrite {} bytes at {to} with a donor's (from {from})", end - to));
            }
        }
        7 | 8 if len >= 4 => {
            // Mostly on a 4-byte boundary, where binary formats keep their words.
            let at = if rng.chance(0.75) { rng.below(len / 4) * 4 } else { rng.below(len - 3) };
            let (value, what) = if rng.chance(0.5) {
                let v = *rng.pick(EXTREME_INTS);
                (v as u32, format!("integer {v}"))
            } else {
                let v = *rng.pick(EXTREME_F32);
                (v.to_bits(), format!("float {v}"))
            };
            data[at..at + 4].copy_from_slice(&word_bytes(value, endian));
            log.push(format!("bytes: word at {at} = {what} ({endian:?} endian)"));
        }
        _ => {
            let at = rng.below(len + 1);
            let n = 1 + rng.below(16);
            let noise: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            data.splice(at..at, noise);
            log.push(format!("bytes: insert {n} random bytes at {at}"));
        }
    }
}

/// A field of a binary header.
#[derive(Clone, Copy)]
pub enum FieldKind {
    /// A signed 32-bit count, size or version.
    Int,
    /// A 32-bit float (a rate, a time).
    Float,
}

#[derive(Clone, Copy)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    pub kind: FieldKind,
}

/// Sets one header field to an extreme or a near miss of its value (+-1, doubled, halved).
pub fn mutate_field(rng: &mut Rng, data: &mut [u8], field: Field, endian: Endian, log: &mut Log) {
    if field.offset + 4 > data.len() {
        return;
    }
    let old = word_at(data, field.offset, endian);
    let (new, what) = match field.kind {
        FieldKind::Int => {
            let old = old as i32 as i64;
            let v = if rng.chance(0.6) {
                *rng.pick(EXTREME_INTS)
            } else {
                *rng.pick(&[old + 1, old - 1, old * 2, old / 2, old + 1000, -old])
            };
            (v as u32, v.to_string())
        }
        FieldKind::Float => {
            let old = f32::from_bits(old);
            let v = if rng.chance(0.6) { *rng.pick(EXTREME_F32) } else { old * *rng.pick(&[-1.0, 2.0, 0.5, 1e6, 1e-6, 1.0001]) };
            (v.to_bits(), v.to_string())
        }
    };
    data[field.offset..field.offset + 4].copy_from_slice(&word_bytes(new, endian));
    log.push(format!("field: {} (byte {}) = {what}", field.name, field.offset));
}

/// The whitespace-separated tokens of `data`, as byte ranges.
fn token_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, b) in data.iter().enumerate() {
        if b.is_ascii_whitespace() {
            if let Some(s) = start.take() {
                spans.push((s, i));
            }
        } else if start.is_none() {
            start = Some(i);
        }
    }
    if let Some(s) = start {
        spans.push((s, data.len()));
    }
    spans
}

fn line_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = 0;
    for (i, &b) in data.iter().enumerate() {
        if b == b'\n' {
            spans.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < data.len() {
        spans.push((start, data.len()));
    }
    spans
}

fn shown(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let text: String = text.chars().take(40).collect();
    format!("{text:?}")
}

/// One mutation of a text format by its tokens and lines: a token replaced by `words` (the
/// format's keywords, numbers near its own counts) or by an extreme number, a token deleted or
/// repeated, a line deleted, repeated, swapped or inserted from `lines`.
pub fn mutate_text(rng: &mut Rng, data: &mut Vec<u8>, words: &[String], lines: &[String], log: &mut Log) {
    let tokens = token_spans(data);
    if tokens.is_empty() {
        data.extend_from_slice(rng.pick(lines).as_bytes());
        log.push("text: a line into the empty file".into());
        return;
    }
    match rng.below(8) {
        0..=2 => {
            let (s, e) = *rng.pick(&tokens);
            let word = if rng.chance(0.5) { rng.pick(words).clone() } else { rng.pick(EXTREME_NUMBER_TEXT).to_string() };
            log.push(format!("text: token {} at byte {s} = {word:?}", shown(&data[s..e])));
            data.splice(s..e, word.into_bytes());
        }
        3 => {
            let (s, e) = *rng.pick(&tokens);
            log.push(format!("text: delete token {} at byte {s}", shown(&data[s..e])));
            data.drain(s..e);
        }
        4 => {
            let (s, e) = *rng.pick(&tokens);
            let copy: Vec<u8> = std::iter::once(b' ').chain(data[s..e].iter().copied()).collect();
            log.push(format!("text: repeat token {} at byte {s}", shown(&data[s..e])));
            data.splice(e..e, copy);
        }
        _ => {
            let spans = line_spans(data);
            let (s, e) = *rng.pick(&spans);
            match rng.below(4) {
                0 => {
                    log.push(format!("text: delete line {} at byte {s}", shown(&data[s..e])));
                    data.drain(s..e);
                }
                1 => {
                    let copy = data[s..e].to_vec();
                    log.push(format!("text: repeat line {} at byte {s}", shown(&copy)));
                    data.splice(e..e, copy);
                }
                2 => {
                    let (s2, e2) = *rng.pick(&spans);
                    if s2 > e || e2 < s {
                        let (first, second) = if s < s2 { ((s, e), (s2, e2)) } else { ((s2, e2), (s, e)) };
                        let a = data[first.0..first.1].to_vec();
                        let b = data[second.0..second.1].to_vec();
                        log.push(format!("text: swap the lines at bytes {} and {}", first.0, second.0));
                        data.splice(second.0..second.1, a);
                        data.splice(first.0..first.1, b);
                    }
                }
                _ => {
                    let line = format!("{}\n", rng.pick(lines));
                    log.push(format!("text: insert line {:?} at byte {s}", line.trim_end()));
                    data.splice(s..s, line.into_bytes());
                }
            }
        }
    }
}

/// The number of values in `value` (itself included) that `wanted` accepts; `key` is the value's
/// key in its object (for an array element, the key of the array).
fn count_values(value: &Value, key: Option<&str>, wanted: &dyn Fn(Option<&str>, &Value) -> bool) -> usize {
    let here = wanted(key, value) as usize;
    here + match value {
        Value::Array(items) => items.iter().map(|v| count_values(v, key, wanted)).sum(),
        Value::Object(map) => map.iter().map(|(k, v)| count_values(v, Some(k), wanted)).sum(),
        _ => 0,
    }
}

/// The key and JSON pointer of the `n`-th value (depth first) that `wanted` accepts.
fn nth_value(
    value: &Value,
    key: Option<&str>,
    pointer: String,
    n: &mut usize,
    wanted: &dyn Fn(Option<&str>, &Value) -> bool,
) -> Option<(Option<String>, String)> {
    if wanted(key, value) {
        if *n == 0 {
            return Some((key.map(str::to_string), pointer));
        }
        *n -= 1;
    }
    match value {
        Value::Array(items) => {
            items.iter().enumerate().find_map(|(i, item)| nth_value(item, key, format!("{pointer}/{i}"), n, wanted))
        }
        Value::Object(map) => map.iter().find_map(|(k, item)| {
            let escaped = k.replace('~', "~0").replace('/', "~1");
            nth_value(item, Some(k.as_str()), format!("{pointer}/{escaped}"), n, wanted)
        }),
        _ => None,
    }
}

/// What a JSON mutation needs to know of its format.
pub struct JsonFormat<'a> {
    /// True for a value holding an index into another array (by its key, or its array's key).
    pub is_index: &'a dyn Fn(Option<&str>) -> bool,
    /// The length of the array an index under that key points into, when the harness knows it.
    pub target_len: &'a dyn Fn(&Value, &str) -> Option<usize>,
    /// Strings the format gives meaning to (types, paths, names).
    pub words: &'a [&'a str],
}

/// One structural mutation of a JSON document: an index pushed out of range (its array's length,
/// one past it, 999, the integer extremes, negative), a number set to an extreme, a value
/// replaced by another type, an object key removed, an array emptied, cut, or grown with one of
/// its own elements (a node made its own child), a string changed to another word of the format.
pub fn mutate_json(rng: &mut Rng, root: &mut Value, format: &JsonFormat<'_>, log: &mut Log) {
    let is_index = |key: Option<&str>, v: &Value| v.is_u64() && (format.is_index)(key);
    let any = |_: Option<&str>, _: &Value| true;
    let mut wanted: &dyn Fn(Option<&str>, &Value) -> bool = if rng.chance(0.5) { &is_index } else { &any };
    let mut count = count_values(root, None, wanted);
    if count == 0 {
        wanted = &any;
        count = count_values(root, None, wanted);
    }
    let mut n = rng.below(count);
    let Some((key, pointer)) = nth_value(root, None, String::new(), &mut n, wanted) else { return };
    // The referenced array's length, read before the value is borrowed for the change.
    let len = key.as_deref().and_then(|k| (format.target_len)(root, k));
    let Some(value) = root.pointer_mut(&pointer) else { return };
    let pointer = if pointer.is_empty() { "/".to_string() } else { pointer };
    let new: Option<Value> = match value {
        Value::Number(number) if number.is_u64() && (format.is_index)(key.as_deref()) && rng.chance(0.8) => {
            let options: Vec<i64> = match len {
                Some(len) => vec![len as i64, len as i64 + 1, len as i64 - 1, 0, 999, u32::MAX as i64, i32::MAX as i64, -1],
                None => vec![999, u32::MAX as i64, i32::MAX as i64, -1, 0, 1],
            };
            Some(Value::from(*rng.pick(&options)))
        }
        Value::Number(number) if rng.chance(0.8) => {
            if number.is_f64() && rng.chance(0.5) {
                Some(Value::from(*rng.pick(&[1e300, -1e300, 1e-300, 1e39, -1e39, 3.4e38, 0.0, -1.0, 1.5, 1e9])))
            } else {
                let old = number.as_i64().unwrap_or(1);
                let near = [old.saturating_add(1), old.saturating_sub(1), old.saturating_mul(2), old.saturating_neg()];
                Some(Value::from(if rng.chance(0.7) { *rng.pick(EXTREME_INTS) } else { *rng.pick(&near) }))
            }
        }
        Value::String(_) if rng.chance(0.7) && !format.words.is_empty() => Some(Value::from(*rng.pick(format.words))),
        Value::Array(items) if !items.is_empty() && rng.chance(0.8) => {
            match rng.below(5) {
                0 => {
                    let i = rng.below(items.len());
                    items.remove(i);
                    log.push(format!("json: remove {pointer}/{i}"));
                }
                1 => {
                    let i = rng.below(items.len());
                    let copy = items[i].clone();
                    items.push(copy);
                    log.push(format!("json: append a copy of {pointer}/{i} to {pointer}"));
                }
                2 => {
                    let keep = rng.below(2);
                    items.truncate(keep);
                    log.push(format!("json: cut {pointer} to {keep} element(s)"));
                }
                3 => {
                    items.reverse();
                    log.push(format!("json: reverse {pointer}"));
                }
                _ => {
                    let v = *rng.pick(EXTREME_INTS);
                    items.push(Value::from(v));
                    log.push(format!("json: append {v} to {pointer}"));
                }
            }
            None
        }
        Value::Object(map) if !map.is_empty() && rng.chance(0.7) => {
            let k = map.keys().nth(rng.below(map.len())).cloned().unwrap_or_default();
            map.remove(&k);
            log.push(format!("json: remove {pointer}/{k}"));
            None
        }
        _ => Some(match rng.below(7) {
            0 => Value::Null,
            1 => Value::from(""),
            2 => Value::Array(Vec::new()),
            3 => Value::Object(Default::default()),
            4 => Value::from(true),
            5 => Value::from(-1),
            _ => Value::from("x"),
        }),
    };
    if let Some(new) = new {
        log.push(format!("json: {pointer} = {}", shown(new.to_string().as_bytes())));
        *value = new;
    }
}
