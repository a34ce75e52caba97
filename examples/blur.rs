fn main() {
    let (w, h) = (1280, 960);
    let src: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 256) as f32 / 255.0).collect();
    for s in [1.25f32, 1.226, 1.545, 1.946, 2.452, 3.09] {
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for _ in 0..5 { acc += homing::vision::scale_space::blur(&src, w, h, s)[1000]; }
        println!("sigma {s}: {:.2} ms ({acc})", t.elapsed().as_secs_f64() * 200.0);
    }
}
