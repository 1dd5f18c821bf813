//! `multipart/form-data` (RFC 7578) over a body already in memory: the parts' names, file
//! names, content types and bytes, borrowed from the body. Strict where sloppiness would hide a
//! truncated upload: a body without its closing delimiter is an error, not fewer parts.

use crate::error::ServeError;

/// One part of a form.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part<'a> {
    /// The `name` of its `Content-Disposition: form-data` header.
    pub name: String,
    /// The `filename`, when the part is a file.
    pub filename: Option<String>,
    /// Its `Content-Type`, when it has one.
    pub content_type: Option<String>,
    /// The bytes, borrowed from the body.
    pub data: &'a [u8],
}

/// The most parts a form may have (a frame has at most five).
pub const MAX_PARTS: usize = 64;

/// The boundary of a `multipart/form-data` content type (`boundary=...`, quoted or not).
pub fn boundary(content_type: &str) -> Result<String, ServeError> {
    let bad = |msg: String| ServeError::bad("content-type", msg);
    let mut params = content_type.split(';');
    let mime = params.next().unwrap_or_default().trim();
    if !mime.eq_ignore_ascii_case("multipart/form-data") {
        return Err(bad(format!(
            "is `{mime}`; a frame is uploaded as multipart/form-data"
        )));
    }
    for p in params {
        let Some((k, v)) = p.split_once('=') else {
            continue;
        };
        if k.trim().eq_ignore_ascii_case("boundary") {
            let v = v.trim();
            let v = v
                .strip_prefix('"')
                .and_then(|v| v.strip_suffix('"'))
                .unwrap_or(v);
            // RFC 2046: 1 to 70 characters.
            if v.is_empty() || v.len() > 70 {
                return Err(bad(format!(
                    "boundary of {} characters; RFC 2046 allows 1 to 70",
                    v.len()
                )));
            }
            return Ok(v.to_string());
        }
    }
    Err(bad("multipart/form-data without a boundary".into()))
}

/// The parts of `body`, delimited by `boundary`. A preamble before the first delimiter and an
/// epilogue after the last are ignored, as RFC 2046 says.
pub fn parse<'a>(body: &'a [u8], boundary: &str) -> Result<Vec<Part<'a>>, ServeError> {
    let bad = |msg: &str| ServeError::bad("body", msg.to_string());
    let delim = format!("--{boundary}");
    let delim = delim.as_bytes();
    // The first delimiter opens the body or follows a CRLF of the preamble.
    let mut at = if body.starts_with(delim) {
        delim.len()
    } else {
        let inner = [b"\r\n".as_slice(), delim].concat();
        find(body, &inner, 0).ok_or_else(|| {
            bad("no multipart boundary in the body (truncated, or not the declared boundary)")
        })? + inner.len()
    };
    let close = [b"\r\n".as_slice(), delim].concat();
    let mut parts = Vec::new();
    loop {
        let rest = &body[at..];
        if rest.starts_with(b"--") {
            return Ok(parts);
        }
        // Transport padding, then the CRLF that ends the delimiter line.
        let pad = rest
            .iter()
            .take_while(|&&b| b == b' ' || b == b'\t')
            .count();
        if !rest[pad..].starts_with(b"\r\n") {
            return Err(bad(if rest.len() <= pad + 1 {
                "truncated: the body ends inside a boundary line"
            } else {
                "a boundary line not followed by CRLF"
            }));
        }
        at += pad + 2;
        if parts.len() == MAX_PARTS {
            return Err(ServeError::bad(
                "body",
                format!("more than {MAX_PARTS} parts"),
            ));
        }
        let head_end = find(body, b"\r\n\r\n", at)
            .filter(|&e| e - at <= MAX_HEADER_BYTES)
            .ok_or_else(|| {
                bad("truncated or oversized part headers (no blank line within 8 KiB)")
            })?;
        let head = std::str::from_utf8(&body[at..head_end])
            .map_err(|_| bad("part headers are not UTF-8"))?;
        let (name, filename, content_type) = headers(head)?;
        let start = head_end + 4;
        let end = find(body, &close, start).ok_or_else(|| {
            ServeError::bad(
                "body",
                format!("truncated: part `{name}` has no closing boundary"),
            )
        })?;
        parts.push(Part {
            name,
            filename,
            content_type,
            data: &body[start..end],
        });
        at = end + close.len();
    }
}

/// The most bytes one part's headers may take.
const MAX_HEADER_BYTES: usize = 8192;

type Disposition = (String, Option<String>, Option<String>);

/// A part's name, file name and content type from its header lines.
fn headers(head: &str) -> Result<Disposition, ServeError> {
    let bad = |msg: String| ServeError::bad("body", msg);
    let (mut name, mut filename, mut content_type) = (None, None, None);
    for line in head.split("\r\n") {
        let Some((k, v)) = line.split_once(':') else {
            return Err(bad(format!("part header `{}` has no colon", clip(line))));
        };
        let k = k.trim();
        if k.eq_ignore_ascii_case("content-disposition") {
            let mut fields = split_params(v);
            let kind = fields.next().unwrap_or_default();
            if !kind.trim().eq_ignore_ascii_case("form-data") {
                return Err(bad(format!(
                    "a part's disposition is `{}`, not form-data",
                    clip(kind.trim())
                )));
            }
            for f in fields {
                if let Some((pk, pv)) = f.split_once('=') {
                    let pv = unquote(pv.trim());
                    match pk.trim().to_ascii_lowercase().as_str() {
                        "name" => name = Some(pv),
                        "filename" => filename = Some(pv),
                        _ => {}
                    }
                }
            }
        } else if k.eq_ignore_ascii_case("content-type") {
            content_type = Some(v.trim().to_string());
        }
    }
    let name = name.ok_or_else(|| {
        bad("a part without a name (Content-Disposition: form-data; name=...)".into())
    })?;
    Ok((name, filename, content_type))
}

/// `;`-separated parameters, a `;` inside quotes kept.
fn split_params(v: &str) -> impl Iterator<Item = &str> {
    let mut quoted = false;
    let mut start = 0;
    let mut out = Vec::new();
    for (i, c) in v.char_indices() {
        match c {
            '"' => quoted = !quoted,
            ';' if !quoted => {
                out.push(&v[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(&v[start..]);
    out.into_iter()
}

/// A quoted string's contents (`\"` and `\\` unescaped), or the token as it is.
fn unquote(v: &str) -> String {
    match v.strip_prefix('"').and_then(|v| v.strip_suffix('"')) {
        Some(inner) => {
            let mut s = String::with_capacity(inner.len());
            let mut esc = false;
            for c in inner.chars() {
                if esc || c != '\\' {
                    s.push(c);
                    esc = false;
                } else {
                    esc = true;
                }
            }
            s
        }
        None => v.to_string(),
    }
}

/// At most 60 characters of a line, for an error message.
pub(crate) fn clip(s: &str) -> String {
    match s.char_indices().nth(60) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s.to_string(),
    }
}

/// The first position at or after `from` where `needle` (not empty) starts.
fn find(hay: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    let (&first, rest) = needle.split_first()?;
    let mut i = from;
    while i + needle.len() <= hay.len() {
        let off = hay[i..=hay.len() - needle.len()]
            .iter()
            .position(|&b| b == first)?;
        i += off;
        if &hay[i + 1..i + needle.len()] == rest {
            return Some(i);
        }
        i += 1;
    }
    None
}
