fn main() {
    let img = homing::vision::GrayImage::load(std::path::Path::new("../shared/data/pairs/graf/img1.png")).unwrap();
    let mut p = homing::vision::SiftParams::default();
    p.scale_space.upsample = std::env::var("UP").is_ok();
    let det = homing::vision::Detector::new(p);
    det.detect(&img);
    let t = std::time::Instant::now();
    let mut n = 0;
    for _ in 0..10 { n += det.detect(&img).len(); }
    println!("{} kp, {:.1} ms per image", n / 10, t.elapsed().as_secs_f64() * 100.0);
}
