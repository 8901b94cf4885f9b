//! The four noise figures of the Kalibr export (`imu.yaml`): from a noise record
//! (`fit --noise FILE`, the Allan deviation of a still record) where it has them, otherwise
//! the holds' shortcuts and the gyro placeholders — with the words each line of the file says
//! about what its figure rests on.

/// The four noise figures of Kalibr's file and what each line says it rests on.
pub struct KalibrNoise {
    pub accel_density: f64,
    pub accel_density_words: String,
    pub accel_density_from_holds: bool,
    pub accel_random_walk: f64,
    pub accel_random_walk_words: String,
    pub gyro_density: f64,
    pub gyro_random_walk: f64,
    pub gyro_words: String,
    pub gyro_rw_words: String,
    pub gyro_measured: bool,
}

impl KalibrNoise {
    /// The noise record's figures where it has them, else the holds' shortcuts and the gyro
    /// placeholders.
    pub fn choose(
        record: Option<(&crate::allan::NoiseSummary, &str)>,
        holds_density: f64,
        holds_random_walk: f64,
        holds_rw_basis: &str,
    ) -> KalibrNoise {
        let placeholder = "NOT CALIBRATED by accelcal: placeholder, replace with your gyroscope's";
        let mut k = KalibrNoise {
            accel_density: holds_density,
            accel_density_words: "estimated from the still holds (shortcut: sigma / sqrt(rate))"
                .into(),
            accel_density_from_holds: true,
            accel_random_walk: holds_random_walk,
            accel_random_walk_words: holds_rw_basis.to_string(),
            gyro_density: super::kalibr::GYRO_NOISE_DENSITY_PLACEHOLDER,
            gyro_random_walk: super::kalibr::GYRO_RANDOM_WALK_PLACEHOLDER,
            gyro_words: placeholder.into(),
            gyro_rw_words: placeholder.into(),
            gyro_measured: false,
        };
        let Some((r, _)) = record else {
            return k;
        };
        let rw_words = |bound: bool| {
            if bound {
                "Allan deviation: an upper bound (the record is too short for the +1/2 slope)"
            } else {
                "Allan deviation, the +1/2 line at tau = 3 s"
            }
        };
        if let Some(d) = r.accel.density {
            k.accel_density = d;
            k.accel_density_words = "Allan deviation, the -1/2 line at tau = 1 s".into();
            k.accel_density_from_holds = false;
        }
        k.accel_random_walk = r.accel.random_walk;
        k.accel_random_walk_words = rw_words(r.accel.random_walk_is_bound).into();
        if let Some(g) = &r.gyro {
            if let Some(d) = g.density {
                k.gyro_density = d;
                k.gyro_random_walk = g.random_walk;
                k.gyro_words = "Allan deviation, the -1/2 line at tau = 1 s".into();
                k.gyro_rw_words = rw_words(g.random_walk_is_bound).into();
                k.gyro_measured = true;
            }
        }
        k
    }
}
