//! The multipart parser: round trips of what the client encodes (proptest), RFC 2046's
//! preamble and epilogue, and every truncation of a body an error, never fewer parts.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_serve::client::form;
use binpick_serve::multipart::{boundary, parse};
use proptest::prelude::*;

fn parts_of(ct: &str, body: &[u8]) -> Vec<(String, Vec<u8>)> {
    let b = boundary(ct).unwrap();
    parse(body, &b)
        .unwrap()
        .into_iter()
        .map(|p| (p.name, p.data.to_vec()))
        .collect()
}

proptest! {
    #[test]
    fn what_the_client_encodes_parses_back(
        parts in prop::collection::vec(("[a-z_]{1,12}", prop::collection::vec(any::<u8>(), 0..300)), 0..6)
    ) {
        let refs: Vec<(&str, &[u8])> = parts.iter().map(|(n, d)| (n.as_str(), d.as_slice())).collect();
        let (ct, body) = form(&refs);
        let got = parts_of(&ct, &body);
        prop_assert_eq!(got, parts);
    }

    #[test]
    fn a_truncated_body_is_an_error_not_fewer_parts(
        data in prop::collection::vec(any::<u8>(), 0..200), cut in 0usize..10_000
    ) {
        let (ct, body) = form(&[("intensity", &data), ("cloud", b"abc")]);
        // The closing delimiter is `--boundary--\r\n`; anything shorter than the body up to
        // its `--` is truncated.
        let end = body.len() - 4;
        let cut = cut % end;
        let b = boundary(&ct).unwrap();
        prop_assert!(parse(&body[..cut], &b).is_err());
    }
}

#[test]
fn preamble_and_epilogue_are_ignored_and_quoted_names_unquoted() {
    let body = b"this is a preamble\r\n--XyZ\r\nContent-Disposition: form-data; name=\"a;b\"; filename=\"f \\\"1\\\".png\"\r\nContent-Type: image/png\r\n\r\nDATA\r\n--XyZ\r\ncontent-disposition: FORM-DATA; name=depth_scale\r\n\r\n0.001\r\n--XyZ--\r\nepilogue";
    let p = parse(body, "XyZ").unwrap();
    assert_eq!(p.len(), 2);
    assert_eq!(p[0].name, "a;b");
    assert_eq!(p[0].filename.as_deref(), Some("f \"1\".png"));
    assert_eq!(p[0].content_type.as_deref(), Some("image/png"));
    assert_eq!(p[0].data, b"DATA");
    assert_eq!(
        (p[1].name.as_str(), p[1].data),
        ("depth_scale", b"0.001".as_slice())
    );
}

#[test]
fn content_types_other_than_form_data_are_refused_by_name() {
    assert!(
        boundary("application/json")
            .unwrap_err()
            .to_string()
            .contains("application/json")
    );
    assert!(
        boundary("multipart/form-data")
            .unwrap_err()
            .to_string()
            .contains("without a boundary")
    );
    assert_eq!(
        boundary("Multipart/Form-Data; charset=utf-8; boundary=\"a b\"").unwrap(),
        "a b"
    );
    assert!(boundary(&format!("multipart/form-data; boundary={}", "x".repeat(71))).is_err());
}

#[test]
fn malformed_part_headers_are_errors() {
    for (body, want) in [
        (&b"--B\r\nno colon here\r\n\r\nx\r\n--B--"[..], "no colon"),
        (
            b"--B\r\nContent-Disposition: attachment; name=a\r\n\r\nx\r\n--B--",
            "not form-data",
        ),
        (
            b"--B\r\nContent-Type: text/plain\r\n\r\nx\r\n--B--",
            "without a name",
        ),
        (
            b"--B\r\nContent-Disposition: form-data; name=a\r\n\r\nx",
            "no closing boundary",
        ),
        (b"garbage without any delimiter", "no multipart boundary"),
        (b"--Bjunk\r\n", "not followed by CRLF"),
    ] {
        let e = parse(body, "B").unwrap_err().to_string();
        assert!(e.contains(want), "{e} should say {want}");
    }
}

#[test]
fn a_body_of_only_the_opening_delimiter_is_truncated() {
    let e = parse(b"--B", "B").unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
}
