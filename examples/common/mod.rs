//! What the timing examples share: their command line, `IMAGE [N]`, read into the image and the
//! number of repetitions, with a clear error (exit 2) for a bad path or count.

use homing::vision::GrayImage;
use std::process::ExitCode;

/// The image and the repetitions (`default` without N) of the command line `IMAGE [N]`, or the
/// exit code after the error has been printed; `name` is the example's, for the usage line.
pub fn image_and_repetitions(name: &str, default: usize) -> Result<(GrayImage, usize), ExitCode> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, times) = match args.as_slice() {
        [p] => (p, default),
        [p, n] => match n.parse::<usize>() {
            Ok(n) if n > 0 => (p, n),
            _ => {
                eprintln!("error: repetitions {n:?}: a whole number of at least 1 is needed");
                return Err(ExitCode::from(2));
            }
        },
        _ => {
            eprintln!("usage: {name} IMAGE [N]");
            return Err(ExitCode::from(2));
        }
    };
    match GrayImage::load(std::path::Path::new(path)) {
        Ok(img) => Ok((img, times)),
        Err(e) => {
            eprintln!("error: {path}: {e}");
            Err(ExitCode::from(2))
        }
    }
}
