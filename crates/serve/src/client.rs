//! A small blocking HTTP/1.1 client over `std::net::TcpStream`, enough to call the service from
//! a test, a load generator or a cell's own smoke check without an HTTP library: keep-alive
//! requests with a `Content-Length` body, answers read to their `Content-Length`.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// An answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The HTTP status.
    pub status: u16,
    /// The body.
    pub body: Vec<u8>,
    /// The server said `Connection: close`: it reads nothing more on this connection (it answers
    /// so when it did not read the whole request body, e.g. a 400, 408, 413 or 429 on an upload).
    pub closes: bool,
}

impl Reply {
    /// The body as text (lossy).
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

/// A `multipart/form-data` body of `parts` (name, bytes): its content type and bytes. The
/// boundary is chosen so that no part contains it.
pub fn form(parts: &[(&str, &[u8])]) -> (String, Vec<u8>) {
    let mut k = 0u64;
    let boundary = loop {
        let b = format!("binpick-form-{k:016x}");
        let hit = parts
            .iter()
            .any(|(_, d)| d.windows(b.len()).any(|w| w == b.as_bytes()));
        if !hit {
            break b;
        }
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
    };
    let mut body = Vec::new();
    for (name, data) in parts {
        body.extend_from_slice(
            format!(
                "--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"; \
                 filename=\"{name}\"\r\nContent-Type: application/octet-stream\r\n\r\n"
            )
            .as_bytes(),
        );
        body.extend_from_slice(data);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}

/// One keep-alive connection.
pub struct Conn {
    reader: BufReader<TcpStream>,
    addr: SocketAddr,
}

impl Conn {
    /// Connects, with `timeout` on every read and write.
    pub fn open(addr: SocketAddr, timeout: Duration) -> std::io::Result<Conn> {
        let s = TcpStream::connect_timeout(&addr, timeout)?;
        s.set_read_timeout(Some(timeout))?;
        s.set_write_timeout(Some(timeout))?;
        s.set_nodelay(true)?;
        Ok(Conn {
            reader: BufReader::new(s),
            addr,
        })
    }

    /// Sends a request and reads its answer.
    pub fn send(
        &mut self,
        method: &str,
        path: &str,
        content_type: Option<&str>,
        body: &[u8],
    ) -> std::io::Result<Reply> {
        let mut head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nContent-Length: {}\r\n",
            self.addr,
            body.len()
        );
        if let Some(ct) = content_type {
            head.push_str(&format!("Content-Type: {ct}\r\n"));
        }
        head.push_str("\r\n");
        let s = self.reader.get_mut();
        s.write_all(head.as_bytes())?;
        s.write_all(body)?;
        s.flush()?;
        self.read_reply()
    }

    /// Reads one answer (status line, headers, a `Content-Length` body).
    pub fn read_reply(&mut self) -> std::io::Result<Reply> {
        let bad = |m: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, m.to_string());
        let mut line = String::new();
        if self.reader.read_line(&mut line)? == 0 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "the connection closed before an answer",
            ));
        }
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("not an HTTP status line"))?;
        let mut len = 0usize;
        let mut closes = false;
        loop {
            line.clear();
            if self.reader.read_line(&mut line)? == 0 {
                return Err(bad("the connection closed inside the headers"));
            }
            let l = line.trim_end();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                let (k, v) = (k.trim(), v.trim());
                if k.eq_ignore_ascii_case("content-length") {
                    len = v.parse().map_err(|_| bad("bad Content-Length"))?;
                } else if k.eq_ignore_ascii_case("connection") {
                    closes = v.split(',').any(|t| t.trim().eq_ignore_ascii_case("close"));
                }
            }
        }
        let mut body = vec![0u8; len];
        self.reader.read_exact(&mut body)?;
        Ok(Reply {
            status,
            body,
            closes,
        })
    }

    /// The stream, to write partial requests in fault tests.
    pub fn stream(&mut self) -> &mut TcpStream {
        self.reader.get_mut()
    }
}

/// `GET path` on a fresh connection.
pub fn get(addr: SocketAddr, path: &str) -> std::io::Result<Reply> {
    Conn::open(addr, Duration::from_secs(30))?.send("GET", path, None, &[])
}

/// `POST /v1/pick` of `parts` on a fresh connection.
pub fn pick(addr: SocketAddr, parts: &[(&str, &[u8])]) -> std::io::Result<Reply> {
    let (ct, body) = form(parts);
    Conn::open(addr, Duration::from_secs(120))?.send("POST", "/v1/pick", Some(&ct), &body)
}
