//! Keypoints into the ideal pinhole image (method §3.1): features are detected in the image
//! the lens formed, and their positions undistorted before any estimation, so that the
//! homography and F relate ideal images of the same K.

use nalgebra::Vector2;

use super::Features;
use crate::camera::Camera;

/// The features as detected and the same features with their keypoints in the ideal pinhole
/// image of `camera`, both without the keypoints the lens model cannot undistort (so that index
/// `i` is the same keypoint in both). Without distortion both are `features`.
pub fn undistort_features(features: Features, camera: &Camera) -> (Features, Features) {
    if camera.distortion.is_none() {
        return (features.clone(), features);
    }
    let mut raw = Features {
        keypoints: Vec::with_capacity(features.len()),
        descriptors: Vec::with_capacity(features.len()),
        ..features.clone()
    };
    // The ideal keypoints are no longer in the image's pixels: no photometric refinement.
    let mut ideal = Features {
        base: None,
        ..raw.clone()
    };
    for (k, d) in features.keypoints.iter().zip(&features.descriptors) {
        let p = Vector2::new(f64::from(k.x), f64::from(k.y));
        if let Some(q) = camera.undistort_pixel(&p) {
            raw.keypoints.push(*k);
            raw.descriptors.push(*d);
            let mut moved = *k;
            moved.x = q.x as f32;
            moved.y = q.y as f32;
            ideal.keypoints.push(moved);
            ideal.descriptors.push(*d);
        }
    }
    (raw, ideal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distortion::Distortion;
    use crate::vision::Keypoint;

    #[test]
    fn keypoints_move_to_the_ideal_image_and_stay_paired() {
        let mut cam = Camera::seed();
        cam.distortion = Distortion::PlumbBob {
            k1: -0.3,
            k2: 0.1,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        let kp = |x: f32, y: f32| Keypoint {
            x,
            y,
            sigma: 1.6,
            angle: 0.0,
            response: 1.0,
            octave: 0,
            layer: 1,
            octave_sigma: 1.6,
        };
        let f = Features {
            width: 640,
            height: 480,
            keypoints: vec![kp(320.0, 240.0), kp(600.0, 50.0), kp(f32::NAN, 3.0)],
            descriptors: vec![
                [0.1; crate::vision::sift::DESCRIPTOR_LEN],
                [0.2; crate::vision::sift::DESCRIPTOR_LEN],
                [0.3; crate::vision::sift::DESCRIPTOR_LEN],
            ],
            first_octave: 0,
            base: None,
        };
        let (raw, ideal) = undistort_features(f, &cam);
        assert_eq!(
            (raw.len(), ideal.len()),
            (2, 2),
            "the NaN keypoint is dropped from both"
        );
        assert_eq!(raw.descriptors, ideal.descriptors);
        // The centre stays; a corner moves outward (barrel distortion had pulled it in), and
        // the lens forms it again where it was detected.
        assert!((ideal.keypoints[0].x - 320.0).abs() < 1e-4);
        let q = Vector2::new(
            f64::from(ideal.keypoints[1].x),
            f64::from(ideal.keypoints[1].y),
        );
        assert!(q.x > 600.0 && q.y < 50.0);
        let back = cam.distort_pixel(&q).unwrap();
        assert!((back - Vector2::new(600.0, 50.0)).norm() < 1e-3);
    }
}
