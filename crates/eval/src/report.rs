//! `OUT/report.html`: one self-contained page of a run — its tables (the run's
//! `tables.md`, as HTML), the PNG renders and a viewer that plays the glTF motions — with
//! every asset inlined, so it opens offline and can be mailed as one file. The viewer is
//! our own (`report/viewer.js`, a 2-D canvas; no third-party code).

use std::path::{Path, PathBuf};

use crate::EvalError;

/// The page's file name inside a run's folder.
pub const FILE: &str = "report.html";
/// Motions beyond this many bytes in all are listed, not embedded (the page stays
/// loadable in a browser).
const EMBED_LIMIT: usize = 48 << 20;

const STYLE: &str = "\
body{font:15px/1.45 system-ui,sans-serif;margin:1.5em auto;max-width:1200px;padding:0 1em;color:#1d2330}
h1{font-size:1.5em}h2{margin-top:1.6em;border-bottom:1px solid #ccd}h3{font-size:1.05em;margin:1.4em 0 .4em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:13px}td,th{border:1px solid #ccd;padding:2px 7px;text-align:left}
th{background:#eef0f5}tr:nth-child(even) td{background:#f8f9fb}code{background:#eef0f5;padding:0 3px;border-radius:3px}
#viewer{border:1px solid #ccd;background:#f4f5f7;touch-action:none;max-width:100%}
.controls{display:flex;gap:.8em;align-items:center;flex-wrap:wrap;margin:.4em 0}#scrub{width:360px}
.renders{display:flex;flex-wrap:wrap;gap:12px}.renders figure{margin:0}.renders img{width:480px;max-width:100%;border:1px solid #ccd}
figcaption{font-size:13px;color:#556}.muted{color:#667;font-size:13px}";

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Inline Markdown of the tables: `**bold**`, `` `code` ``, `[text](url)`.
fn inline(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    let (mut bold, mut code) = (false, false);
    while let Some(c) = rest.chars().next() {
        if !code && rest.starts_with("**") {
            out.push_str(if bold { "</strong>" } else { "<strong>" });
            bold = !bold;
            rest = &rest[2..];
            continue;
        }
        if c == '`' {
            out.push_str(if code { "</code>" } else { "<code>" });
            code = !code;
            rest = &rest[1..];
            continue;
        }
        if !code
            && c == '['
            && let Some((text, after)) = rest[1..].split_once("](")
            && let Some((url, tail)) = after.split_once(')')
            && !text.contains('[')
            && !url.contains(' ')
        {
            out.push_str(&format!("<a href=\"{}\">{}</a>", escape(url), escape(text)));
            rest = tail;
            continue;
        }
        out.push_str(&escape(&c.to_string()));
        rest = &rest[c.len_utf8()..];
    }
    if code {
        out.push_str("</code>");
    }
    if bold {
        out.push_str("</strong>");
    }
    out
}

fn cells(line: &str) -> Vec<&str> {
    let t = line.trim().trim_start_matches('|').trim_end_matches('|');
    t.split('|').map(str::trim).collect()
}

/// The subset of Markdown that [`crate::tables`] writes — paragraphs, a bold line as a
/// heading, pipe tables — as HTML.
pub fn markdown_to_html(md: &str) -> String {
    let mut html = String::new();
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if l.is_empty() {
            i += 1;
            continue;
        }
        if l.starts_with('|') {
            let mut rows = Vec::new();
            while i < lines.len() && lines[i].trim().starts_with('|') {
                rows.push(lines[i]);
                i += 1;
            }
            html.push_str("<table>\n");
            let sep = |r: &str| {
                cells(r)
                    .iter()
                    .all(|c| !c.is_empty() && c.chars().all(|x| matches!(x, '-' | ':')))
            };
            let header = rows.len() > 1 && sep(rows[1]);
            for (k, r) in rows.iter().enumerate() {
                if header && k == 1 {
                    continue;
                }
                let tag = if header && k == 0 { "th" } else { "td" };
                html.push_str("<tr>");
                for c in cells(r) {
                    html.push_str(&format!("<{tag}>{}</{tag}>", inline(c)));
                }
                html.push_str("</tr>\n");
            }
            html.push_str("</table>\n");
            continue;
        }
        if let Some(h) = l.strip_prefix('#') {
            html.push_str(&format!(
                "<h3>{}</h3>\n",
                inline(h.trim_start_matches('#').trim())
            ));
            i += 1;
            continue;
        }
        if l.starts_with("**")
            && l.ends_with("**")
            && l.len() > 4
            && !l[2..l.len() - 2].contains("**")
        {
            html.push_str(&format!("<h3>{}</h3>\n", inline(&l[2..l.len() - 2])));
            i += 1;
            continue;
        }
        let mut para = Vec::new();
        while i < lines.len() && !lines[i].trim().is_empty() && !lines[i].trim().starts_with('|') {
            para.push(lines[i].trim());
            i += 1;
        }
        html.push_str(&format!("<p>{}</p>\n", inline(&para.join(" "))));
    }
    html
}

/// Standard base64 (RFC 4648, padded).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// Files of `dir` with extension `ext`, sorted by name (none when the folder is absent).
fn files(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, EvalError> {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => {
            return Err(EvalError::File {
                path: dir.to_owned(),
                message: e.to_string(),
            });
        }
    };
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == ext) && p.is_file())
        .collect();
    v.sort();
    Ok(v)
}

fn read(path: &Path) -> Result<Vec<u8>, EvalError> {
    std::fs::read(path).map_err(|e| EvalError::File {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// "00003_tpgp.glb" → "sample 3, tpgp".
fn label(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match stem.split_once('_') {
        Some((n, m)) => format!(
            "sample {}, {m}",
            n.trim_start_matches('0').parse::<u64>().unwrap_or(0)
        ),
        None => stem,
    }
}

/// The page of the run in `out`: `title`, its tables (`markdown`), and whatever
/// `out/renders/*.png` and `out/motions/*.glb` hold. Returns the page's HTML.
pub fn html(out: &Path, title: &str, markdown: &str) -> Result<String, EvalError> {
    let mut page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{t}</title><style>{STYLE}</style></head>\n<body>\n<h1>{t}</h1>\n",
        t = escape(title)
    );
    let motions = files(&out.join("motions"), "glb")?;
    page.push_str("<h2>Motions</h2>\n");
    if motions.is_empty() {
        page.push_str("<p class=\"muted\">No motions in this run (`tpgp eval --gltf N` writes the first N samples of every method).</p>\n");
    } else {
        page.push_str(
            "<div class=\"controls\"><select id=\"pick\" aria-label=\"motion\"></select>\
             <button id=\"play\">pause</button>\
             <input id=\"scrub\" type=\"range\" min=\"0\" max=\"1000\" value=\"0\" aria-label=\"time\">\
             <select id=\"speed\" aria-label=\"speed\"><option value=\"0.25\">¼×</option>\
             <option value=\"0.5\">½×</option><option value=\"1\" selected>1×</option></select>\
             <span id=\"frame\"></span></div>\n\
             <canvas id=\"viewer\" width=\"800\" height=\"450\"></canvas>\n\
             <p class=\"muted\"><span id=\"tracks\"></span> — left to right. The hand is red in \
             frames where it overlaps the object (the frame's term of TPV above zero). Drag to \
             turn, wheel to zoom; each file is also in <code>motions/</code> as glTF 2.0 for \
             Blender or any glTF viewer.</p>\n",
        );
        let mut total = 0;
        let mut left = Vec::new();
        for p in &motions {
            let bytes = read(p)?;
            total += bytes.len();
            if total > EMBED_LIMIT {
                left.push(
                    p.file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                );
                continue;
            }
            page.push_str(&format!(
                "<script type=\"application/octet-stream\" class=\"motion\" data-name=\"{}\">{}</script>\n",
                escape(&label(p)),
                base64(&bytes)
            ));
        }
        if !left.is_empty() {
            page.push_str(&format!(
                "<p class=\"muted\">Not embedded (past {} MB in all), open them from <code>motions/</code>: {}</p>\n",
                EMBED_LIMIT >> 20,
                escape(&left.join(", "))
            ));
        }
        page.push_str(&format!(
            "<script>\n{}\n</script>\n",
            include_str!("report/viewer.js")
        ));
    }
    page.push_str("<h2>Tables</h2>\n");
    page.push_str(&markdown_to_html(markdown));
    let renders = files(&out.join("renders"), "png")?;
    page.push_str("<h2>Renders</h2>\n");
    if renders.is_empty() {
        page.push_str("<p class=\"muted\">No renders in this run.</p>\n");
    } else {
        page.push_str("<p class=\"muted\">The object and six frames of each trajectory, ghosted; hand triangles inside the object in red.</p>\n<div class=\"renders\">\n");
        for p in &renders {
            let name = escape(&label(p));
            page.push_str(&format!(
                "<figure><img alt=\"{name}\" src=\"data:image/png;base64,{}\"><figcaption>{name}</figcaption></figure>\n",
                base64(&read(p)?)
            ));
        }
        page.push_str("</div>\n");
    }
    page.push_str("</body></html>\n");
    Ok(page)
}

/// Copies the shards' `motions/*.glb` and `renders/*.png` into `out`'s folders of the
/// same names, so a merged run's page shows them (names are `{sample}_{method}`: shards
/// hold disjoint samples; a file already in `out` is left as it is). Returns how many
/// files were copied.
pub fn gather(shards: &[PathBuf], out: &Path) -> Result<usize, EvalError> {
    let mut n = 0;
    for (sub, ext) in [("motions", "glb"), ("renders", "png")] {
        let dest = out.join(sub);
        for shard in shards {
            for f in files(&shard.join(sub), ext)? {
                let Some(name) = f.file_name() else { continue };
                let to = dest.join(name);
                if to.exists() {
                    continue;
                }
                std::fs::create_dir_all(&dest).map_err(|e| EvalError::File {
                    path: dest.clone(),
                    message: e.to_string(),
                })?;
                util::atomic::write_bytes(&to, &read(&f)?).map_err(|e| EvalError::File {
                    path: e.path,
                    message: e.message,
                })?;
                n += 1;
            }
        }
    }
    Ok(n)
}

/// Writes `out/report.html` (atomically) and returns its path.
pub fn write(out: &Path, title: &str, markdown: &str) -> Result<PathBuf, EvalError> {
    let page = html(out, title, markdown)?;
    let path = out.join(FILE);
    util::atomic::write_bytes(&path, page.as_bytes()).map_err(|e| EvalError::File {
        path: e.path,
        message: e.message,
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648s_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (i, o) in cases {
            assert_eq!(base64(i.as_bytes()), o, "{i:?}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn tables_become_html_and_text_is_escaped() {
        let md = "Ours: `open-hand` <b> & co; see [docs](docs/a.md).\n\n\
                  **Table I — trajectories**\n\n\
                  | Method | GSR (%) ↑ |\n| --- | --- |\n| tpgp | 72.2 [62.6, 81.7] |\n| a<b | **x** |\n";
        let h = markdown_to_html(md);
        assert_eq!(
            h,
            "<p>Ours: <code>open-hand</code> &lt;b&gt; &amp; co; see <a href=\"docs/a.md\">docs</a>.</p>\n\
             <h3>Table I — trajectories</h3>\n\
             <table>\n<tr><th>Method</th><th>GSR (%) ↑</th></tr>\n\
             <tr><td>tpgp</td><td>72.2 [62.6, 81.7]</td></tr>\n\
             <tr><td>a&lt;b</td><td><strong>x</strong></td></tr>\n</table>\n"
        );
    }

    #[test]
    fn a_page_without_motions_or_renders_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "t <1>", "| a |\n| --- |\n| 1 |\n").unwrap();
        let h = std::fs::read_to_string(p).unwrap();
        assert!(h.contains("<title>t &lt;1&gt;</title>"));
        assert!(h.contains("No motions in this run") && h.contains("No renders in this run"));
        assert!(!h.contains("<script>"), "no viewer without motions");
    }
}
