//! `ssdf demo` end to end, and its 3-D view checked in a headless browser as a person would see
//! it. The browser part needs Chromium (`chromium` on PATH, or `CHROMIUM=/path`); `.ci/run`
//! installs Debian's `chromium`. Without it that part prints SKIP and passes.
mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{fails_with, ok, ssdf};

fn skip(msg: &str) {
    // Bypass the test harness's capture so the reason is always visible.
    let _ = writeln!(std::io::stderr(), "SKIP: {msg}");
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    ["chromium", "chromium-browser", "google-chrome"].iter().find_map(|name| {
        std::env::var_os("PATH")?.to_str()?.split(':').map(|d| Path::new(d).join(name)).find(|p| p.is_file())
    })
}

fn browser(bin: &Path, extra: &[&str], page: &Path) -> std::process::Output {
    browser_at(bin, extra, page, "", (1280, 800))
}

/// Chromium on `page` + `fragment` (`#play&s=2`, …) in a window of `size` px, virtual time.
fn browser_at(bin: &Path, extra: &[&str], page: &Path, fragment: &str, size: (u32, u32)) -> std::process::Output {
    let url = format!("file://{}{fragment}", page.canonicalize().unwrap().display());
    // A profile of this call's own: the tests run browsers side by side.
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let profile = std::env::temp_dir().join(format!("ssdf-chromium-{}-{k}", std::process::id()));
    let out = Command::new(bin)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            &format!("--window-size={},{}", size.0, size.1),
            "--virtual-time-budget=8000",
            &format!("--user-data-dir={}", profile.display()),
        ])
        .args(extra)
        .arg(&url)
        .output()
        .expect("run chromium");
    let _ = std::fs::remove_dir_all(&profile);
    out
}

/// The `#ssdf-status` element's attributes after the page ran (`--dump-dom`): name → value.
fn page_status(
    bin: &Path,
    page: &Path,
    fragment: &str,
    size: (u32, u32),
) -> std::collections::BTreeMap<String, String> {
    let dom = browser_at(bin, &["--dump-dom"], page, fragment, size);
    let text = String::from_utf8_lossy(&dom.stdout);
    let start =
        text.find("<div id=\"ssdf-status\"").unwrap_or_else(|| panic!("no status element in {fragment} at {size:?}"));
    let tag = &text[start..start + text[start..].find('>').unwrap()];
    let mut attrs = std::collections::BTreeMap::new();
    for part in tag.split("\" ").map(str::trim) {
        if let Some((k, v)) = part.split_once("=\"") {
            attrs.insert(k.rsplit(' ').next().unwrap().to_string(), v.trim_end_matches('"').to_string());
        }
    }
    attrs.insert("text".into(), text.to_string());
    attrs
}

#[test]
fn demo_writes_everything_and_the_view_renders_in_a_browser() {
    let dir = std::env::temp_dir().join(format!("ssdf-demo-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = ssdf(&["demo", "--seed", "0", "--samples", "2000", "--out", dir.to_str().unwrap()]);
    let stdout = ok(&out);
    assert!(stdout.contains("unaware") && stdout.contains("proposed"), "{stdout}");
    for f in [
        "problem.json",
        "path_unaware.json",
        "path_proposed.json",
        "summary.json",
        "scene.png",
        "risk.png",
        "view.html",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let rows = summary.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["status"], "solved", "the baseline plans this problem");
    for r in rows {
        if let Some(risk) = r["mc_risk"].as_f64() {
            let ci: Vec<f64> = r["ci95"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert!((0.0..=1.0).contains(&risk) && ci[0] <= risk && risk <= ci[1], "{r}");
        }
    }
    // The path files follow the `ssdf plan` contract and re-check with `ssdf risk`.
    let risk = ssdf(&[
        "risk",
        "--problem",
        dir.join("problem.json").to_str().unwrap(),
        "--path",
        dir.join("path_unaware.json").to_str().unwrap(),
        "--samples",
        "2000",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&ok(&risk)).unwrap();
    assert!(
        (v["risk"].as_f64().unwrap() - rows[0]["mc_risk"].as_f64().unwrap()).abs() < 1e-12,
        "same seed, same estimate"
    );

    let page = dir.join("view.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing is fetched (no external scripts, styles or imports).
    assert!(html.contains("three.js") && !html.contains("/*__DATA__*/"));
    assert!(!html.contains("<script src") && !html.contains("<link ") && !html.contains("from 'http"));
    let Some(bin) = chromium() else {
        skip("no Chromium found (install Debian's `chromium` or set CHROMIUM): the 3-D view was not opened");
        return;
    };
    // 1. The page loads, runs, renders a frame and reports no error.
    let dom = browser(&bin, &["--dump-dom"], &page);
    let dom_text = String::from_utf8_lossy(&dom.stdout);
    let status = dom_text.find("id=\"ssdf-status\"").map(|i| &dom_text[i..(i + 300).min(dom_text.len())]).unwrap_or("");
    assert!(
        status.contains("data-state=\"rendered\"") && status.contains("data-errors=\"0\""),
        "page status: {status}"
    );
    // 2. The screenshot is a drawn scene, not a blank page.
    let shot = dir.join("shot.png");
    let s = browser(&bin, &[&format!("--screenshot={}", shot.display())], &page);
    assert!(shot.is_file(), "no screenshot: {}", String::from_utf8_lossy(&s.stderr));
    let decoder = png::Decoder::new(std::fs::File::open(&shot).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(channels).collect();
    let background = [0xf4u8, 0xf5, 0xf7];
    let drawn = px.iter().filter(|p| p[..3].iter().zip(&background).any(|(a, b)| a.abs_diff(*b) > 12)).count();
    let mut colours: Vec<u32> = px.iter().map(|p| (p[0] as u32) << 16 | (p[1] as u32) << 8 | p[2] as u32).collect();
    colours.sort_unstable();
    colours.dedup();
    // The table, the robot and the spheres fill a good part of the frame (over 1/7 of it; the
    // panels alone are white, within 12 levels of the background) in many shades.
    assert!(drawn * 7 > px.len(), "only {drawn} of {} pixels differ from the background", px.len());
    assert!(colours.len() > 500, "only {} distinct colours", colours.len());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The 3-D view as a reader meets it: the proposed path shown on open, real-time playback, a
/// layout whose controls never cover the robot at three window widths, σ colouring that shows
/// varied σ and says when σ is uniform.
#[test]
fn the_view_opens_on_the_proposed_path_plays_in_real_time_and_keeps_the_robot_clear() {
    let Some(bin) = chromium() else {
        skip("no Chromium found (install Debian's `chromium` or set CHROMIUM): the 3-D view was not opened");
        return;
    };
    let dir = std::env::temp_dir().join(format!("ssdf-view-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    ok(&ssdf(&["demo", "--seed", "0", "--samples", "500", "--out", dir.to_str().unwrap()]));
    let page = dir.join("view.html");
    // Playback: the whole path in the asked 2 s (virtual time), whatever the frame rate.
    let st = page_status(&bin, &page, "#play&s=2&norender", (1400, 900));
    assert_eq!(st.get("data-state").map(String::as_str), Some("rendered"), "{st:?}");
    assert_eq!(st.get("data-selected").map(String::as_str), Some("proposed"), "the proposed path is shown on open");
    let ms: f64 = st.get("data-play-ms").expect("playback reached the end").parse().unwrap();
    assert!((1600.0..=2400.0).contains(&ms), "playback of a 2 s path took {ms} ms");
    // Layout: the control panel never covers the robot, at three widths.
    for size in [(1400, 900), (1024, 768), (800, 900)] {
        let st = page_status(&bin, &page, "", size);
        assert_eq!(st.get("data-errors").map(String::as_str), Some("0"), "{size:?}: {st:?}");
        assert_eq!(st.get("data-overlap").map(String::as_str), Some("0"), "{size:?}: the panel covers the robot");
    }
    // σ colouring: uniform σ (the paper's problems) is said, not drawn as a colour bar.
    let st = page_status(&bin, &page, "#colour=sigma", (1400, 900));
    assert_eq!(st.get("data-colours").map(String::as_str), Some("1"), "{:?}", st.get("data-colours"));
    assert!(st["text"].contains("Every sphere has σ = 2.0 cm"), "uniform σ is stated");
    // Varied σ: as many colours as σ values.
    let html = std::fs::read_to_string(&page).unwrap();
    let start = html.find("id=\"ssdf-data\">").unwrap() + "id=\"ssdf-data\">".len();
    let end = start + html[start..].find("</script>").unwrap();
    let mut data: ssdf_viz::viewer::ViewerScene =
        serde_json::from_str(&html[start..end].replace("<\\/", "</")).unwrap();
    let n = data.sphere_sigma.len();
    data.sphere_sigma = (0..n).map(|i| [0.01, 0.02, 0.03][i % 3]).collect();
    data.sigma_min = 0.01;
    data.sigma_max = 0.03;
    let varied = dir.join("varied.html");
    ssdf_viz::viewer::write_viewer(&varied, &data).unwrap();
    let st = page_status(&bin, &varied, "#colour=sigma&norender", (1400, 900));
    assert_eq!(st.get("data-colours").map(String::as_str), Some("3"), "three σ values, three colours: {st:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_rejects_bad_arguments() {
    fails_with(&ssdf(&["demo", "--samples", "0", "--out", "/tmp/ssdf-demo-bad"]), "--samples");
    fails_with(&ssdf(&["demo", "--model", "/nonexistent/model", "--out", "/tmp/ssdf-demo-bad"]), "--model");
}

/// `ssdf demo --model oracle`: the planner with exact distances must solve the built-in problem
/// and its Monte-Carlo risk (the demo's own independent estimate) must stay within the bound
/// while the uncertainty-unaware path's is far above it.
#[test]
fn demo_with_the_oracle_solves_within_its_bound() {
    let dir = std::env::temp_dir().join(format!("ssdf-demo-oracle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    ok(&ssdf(&["demo", "--model", "oracle", "--samples", "4000", "--out", dir.to_str().unwrap()]));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let rows = summary.as_array().unwrap();
    let proposed = rows.iter().find(|r| r["method"] == "proposed").unwrap();
    let unaware = rows.iter().find(|r| r["method"] == "unaware").unwrap();
    assert_eq!(proposed["status"], "solved", "{proposed}");
    let bound = proposed["risk_bound"].as_f64().unwrap();
    assert!(bound <= 0.1 + 1e-12, "{proposed}");
    assert!(proposed["ci95"][0].as_f64().unwrap() <= bound, "MC risk above the bound: {proposed}");
    assert!(unaware["ci95"][0].as_f64().unwrap() > bound, "{unaware}");
    let _ = std::fs::remove_dir_all(&dir);
}
