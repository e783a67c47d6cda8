//! Headless rendering (MuJoCo's renderer on EGL, Mesa's software OpenGL without a GPU): the
//! scripted expert opening the microwave, drawn into PNG frames and a GIF.

use std::path::Path;
use std::process::Command;

use image::AnimationDecoder;

const BIN: &str = env!("CARGO_BIN_EXE_kitchen-sac");

fn mean_difference(a: &image::RgbImage, b: &image::RgbImage, x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> f64 {
    let mut total = 0.0;
    let mut count = 0.0;
    for j in y {
        for i in x.clone() {
            let (p, q) = (a.get_pixel(i, j), b.get_pixel(i, j));
            total += (0..3).map(|c| (f64::from(p[c]) - f64::from(q[c])).abs()).sum::<f64>() / 3.0;
            count += 1.0;
        }
    }
    total / count
}

#[test]
fn the_expert_opening_the_microwave_renders_to_frames_and_a_gif() {
    let out = std::env::temp_dir().join(format!("kitchen-sac-render-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(BIN).args(["render", "--expert", "--task", "microwave", "--every", "10", "--out"]).arg(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}{}", stdout, String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains(": success"), "the expert opens the microwave: {stdout}");

    let mut frames: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "png")).collect();
    frames.sort();
    assert!(frames.len() >= 4, "{frames:?}");
    let open = |p: &Path| image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8();
    let (first, last) = (open(&frames[0]), open(frames.last().unwrap()));
    assert_eq!(first.dimensions(), (320, 240));
    // The camera looks at the door's hinge (the image centre): the door's top edge, above where
    // the arm reaches, moved as it swung open, while the wall in the top-left corner stayed.
    let door = mean_difference(&first, &last, 140..240, 100..140);
    let wall = mean_difference(&first, &last, 0..40, 0..40);
    assert!(door > 5.0, "the door region changed by {door:.1} grey levels on average");
    assert!(wall < 2.0, "the wall changed by {wall:.1}");
    assert!(first.pixels().any(|p| p[0] != first.get_pixel(0, 0)[0]), "not a blank image");

    let gif = std::fs::File::open(out.join("episode.gif")).unwrap();
    let decoded = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).unwrap().into_frames().collect_frames().unwrap();
    assert_eq!(decoded.len(), frames.len(), "one GIF frame per PNG frame");
    assert_eq!(decoded[0].buffer().dimensions(), (320, 240));
}

#[test]
fn an_output_folder_that_cannot_be_written_is_named() {
    let blocker = std::env::temp_dir().join(format!("kitchen-sac-render-blocker-{}", std::process::id()));
    std::fs::write(&blocker, "a file, not a folder").unwrap();
    let out = blocker.join("video");
    let run = Command::new(BIN).args(["render", "--expert", "--task", "microwave", "--every", "50", "--out"]).arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains(&out.display().to_string()), "{stderr}");
    assert_eq!(std::fs::read_to_string(&blocker).unwrap(), "a file, not a folder", "nothing overwritten");
}
