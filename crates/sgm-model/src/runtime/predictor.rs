//! A streaming predictor for robots and live trackers: push observations frame by
//! frame, get every tracked person's K futures with their probabilities.
//!
//! ```text
//! update(time, [Observation { id, x, y }])   validate the whole frame first (time order,
//!                                            finite positions, one row per id, a physical
//!                                            speed bound), then apply it; drop ids unseen for
//!                                            longer than `max_unseen`
//! forecast()                                 for every id seen at least twice:
//!   history on the model's grid  τ_s = now − (T_obs − 1 − s)·dt,  s = 0..T_obs
//!     inside an id's observations:  linear interpolation between the two around τ
//!     before its first one:         constant velocity back from its first two
//!     after its last one (unseen):  constant velocity on from its last two
//!   → Sgm::forward on [1, N, T_obs, 2] (positions less the scene's origin; the robot, when
//!     `robot` names a tracked id, as the ego) → per id K modes, most probable first, each T'
//!     positions at now + k·dt in the caller's frame
//! ```
//!
//! The model was trained on windows in which every agent is present at every observed step
//! (the data's `min_agents` rule), so a person who appeared a moment ago gets a history that
//! looks like what the model saw: walking into view at their first observed velocity, rather
//! than standing still at their first position and then starting (the padding `sgm-sim
//! navigate` used, which the model never saw in training). The model has no per-step mask to
//! say which steps are filled in.
//!
//! Units are the checkpoint's: metres for the shipped ETH/UCY and simulated models. Positions
//! are handled in f64 and the scene is shifted to an origin near its people before the model
//! (f32) sees it, so large map coordinates keep their precision; the model is translation
//! invariant, so the shift changes nothing else.
//!
//! ```
//! use burn::prelude::*;
//! use sgm_model::{Observation, Predictor, PredictorSettings, SgmConfig};
//!
//! # #[allow(deprecated)]
//! let device = Device::ndarray();
//! // `Predictor::load("models/zara1", &device)?` for a shipped model; here an untrained one.
//! let config = SgmConfig::tiny();
//! let settings = PredictorSettings { robot: Some(0), ..PredictorSettings::default() };
//! let mut predictor = Predictor::new(config.init(&device), &config, &device, settings);
//! for k in 0..10 {
//!     let t = 0.1 * k as f64; // the tracker's clock, any rate
//!     let frame = [
//!         Observation { id: 0, x: 1.0 * t, y: 0.0 },       // the robot
//!         Observation { id: 7, x: 5.0 - 1.2 * t, y: 0.4 }, // a pedestrian
//!     ];
//!     predictor.update(t, &frame)?;
//! }
//! for person in predictor.forecast()? {
//!     let best = &person.modes[0]; // most probable first
//!     println!("{}: p = {:.2}, at {:.1} s at {:?}", person.id, best.probability,
//!              person.times[0], best.path[0]);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Dimension legend: N tracked people, T_obs observed steps, T' predicted steps, K modes.

use std::collections::{BTreeMap, HashSet, VecDeque};
use std::path::Path;

use burn::prelude::*;

use crate::checkpoint::{CheckpointError, load_model};
use crate::config::SgmConfig;
use crate::model::{Sgm, SgmInput};

/// One person's position in one frame, in the checkpoint's units (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The tracker's id.
    pub id: i64,
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
}

/// How the predictor treats its stream.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorSettings {
    /// Seconds an id may go unseen before it is dropped (default 1.0: ten frames at 10 Hz).
    pub max_unseen: f64,
    /// m/s: an id that moves faster than this between two of its observations is an error
    /// (default 12, faster than anyone runs; a tracker's id switch jumps much farther).
    pub max_speed: f64,
    /// The robot's id: forecast with everyone else and used as the ego (the paper's
    /// robot-centric frame); `None`: the most central person is the ego.
    pub robot: Option<i64>,
}

impl Default for PredictorSettings {
    fn default() -> Self {
        Self {
            max_unseen: 1.0,
            max_speed: 12.0,
            robot: None,
        }
    }
}

/// Why a frame was refused; the predictor's state is as it was before that frame.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PredictorError {
    /// The frame's time is not finite.
    #[error("frame time {time} is not a finite number of seconds")]
    BadTime {
        /// The time given.
        time: f64,
    },
    /// The frame is not later than the last one.
    #[error(
        "frame at time {time} s is not after the last frame ({last} s): frames must arrive in time order"
    )]
    OutOfOrder {
        /// The time given.
        time: f64,
        /// The last frame's time.
        last: f64,
    },
    /// A position is NaN or infinite.
    #[error("id {id} at time {time} s: position ({x}, {y}) is not finite")]
    NotFinite {
        /// The id.
        id: i64,
        /// The frame's time.
        time: f64,
        /// x given.
        x: f64,
        /// y given.
        y: f64,
    },
    /// One id twice in one frame.
    #[error("id {id} appears more than once in the frame at time {time} s")]
    Duplicate {
        /// The id.
        id: i64,
        /// The frame's time.
        time: f64,
    },
    /// An id moved faster than the physical bound since its last observation.
    #[error(
        "id {id} at time {time} s: moved {distance:.2} m in {elapsed:.3} s ({speed:.1} m/s), faster than the bound of {bound} m/s (a tracker id switch?)"
    )]
    Jump {
        /// The id.
        id: i64,
        /// The frame's time.
        time: f64,
        /// Distance from its last observation.
        distance: f64,
        /// Seconds since its last observation.
        elapsed: f64,
        /// distance / elapsed.
        speed: f64,
        /// The bound ([`PredictorSettings::max_speed`]).
        bound: f64,
    },
}

/// One future of one person.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// Its probability π (the K of one person sum to 1).
    pub probability: f32,
    /// T' positions at [`Forecast::times`], the caller's frame.
    pub path: Vec<[f64; 2]>,
}

/// One tracked person's forecast.
#[derive(Debug, Clone, PartialEq)]
pub struct Forecast {
    /// The tracker's id.
    pub id: i64,
    /// The T' times of every mode's positions (now + k·dt, the caller's time base).
    pub times: Vec<f64>,
    /// K modes, most probable first.
    pub modes: Vec<Mode>,
}

/// One id's raw observations (time-ordered) and when it was last seen.
#[derive(Debug, Clone, PartialEq)]
struct Track {
    samples: VecDeque<(f64, [f64; 2])>,
}

impl Track {
    fn last(&self) -> (f64, [f64; 2]) {
        *self.samples.back().expect("a track has an observation")
    }

    /// Constant velocity through two samples, evaluated at `t`.
    fn line(a: (f64, [f64; 2]), b: (f64, [f64; 2]), t: f64) -> [f64; 2] {
        let w = (t - a.0) / (b.0 - a.0);
        [
            a.1[0] + w * (b.1[0] - a.1[0]),
            a.1[1] + w * (b.1[1] - a.1[1]),
        ]
    }

    /// The position at `t` (needs two samples): interpolated inside, extrapolated at constant
    /// velocity outside (see the module docs).
    fn at(&self, t: f64) -> [f64; 2] {
        let s = &self.samples;
        let n = s.len();
        if t <= s[0].0 {
            return Self::line(s[0], s[1], t);
        }
        if t >= s[n - 1].0 {
            return Self::line(s[n - 2], s[n - 1], t);
        }
        let hi = s.partition_point(|&(ts, _)| ts < t); // first sample at or after t, ≥ 1
        Self::line(s[hi - 1], s[hi], t)
    }
}

/// The streaming predictor: a model plus each person's history.
#[derive(Debug)]
pub struct Predictor {
    model: Sgm,
    device: Device,
    t_obs: usize,
    dt: f64,
    settings: PredictorSettings,
    now: Option<f64>,
    tracks: BTreeMap<i64, Track>,
}

impl Predictor {
    /// The model of a model directory (`best/` of a run, or `models/<scene>`), with the default
    /// [`PredictorSettings`].
    ///
    /// # Errors
    /// The directory's config or weights do not load ([`load_model`]).
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self, CheckpointError> {
        let (config, model) = load_model(dir, device)?;
        Ok(Self::new(
            model,
            &config,
            device,
            PredictorSettings::default(),
        ))
    }

    /// A predictor around a model built from `config`.
    pub fn new(
        model: Sgm,
        config: &SgmConfig,
        device: &Device,
        settings: PredictorSettings,
    ) -> Self {
        Self {
            model,
            device: device.clone(),
            t_obs: config.t_obs,
            dt: config.dt,
            settings,
            now: None,
            tracks: BTreeMap::new(),
        }
    }

    /// The same predictor with other settings (the history is kept).
    pub fn with_settings(mut self, settings: PredictorSettings) -> Self {
        self.settings = settings;
        self
    }

    /// Its settings.
    pub fn settings(&self) -> &PredictorSettings {
        &self.settings
    }

    /// Replaces its settings (the history is kept).
    pub fn set_settings(&mut self, settings: PredictorSettings) {
        self.settings = settings;
    }

    /// Forgets every track and the last frame's time (a new stream).
    pub fn clear(&mut self) {
        self.tracks.clear();
        self.now = None;
    }

    /// The model's step (s) and observed steps.
    pub fn grid(&self) -> (f64, usize) {
        (self.dt, self.t_obs)
    }

    /// The time of the last frame taken.
    pub fn now(&self) -> Option<f64> {
        self.now
    }

    /// The ids being tracked (seen within `max_unseen`), in ascending order.
    pub fn tracked(&self) -> Vec<i64> {
        self.tracks.keys().copied().collect()
    }

    /// Takes one frame. Everyone in it is checked before anything changes: on an error the
    /// predictor is exactly as it was.
    ///
    /// # Errors
    /// A time that is not finite or not after the last frame's, a position that is not
    /// finite, an id twice in the frame, or an id that moved faster than `max_speed` since it
    /// was last seen; each names the id and time.
    pub fn update(&mut self, time: f64, frame: &[Observation]) -> Result<(), PredictorError> {
        if !time.is_finite() {
            return Err(PredictorError::BadTime { time });
        }
        if let Some(last) = self.now
            && time <= last
        {
            return Err(PredictorError::OutOfOrder { time, last });
        }
        let mut seen = HashSet::with_capacity(frame.len());
        for o in frame {
            if !(o.x.is_finite() && o.y.is_finite()) {
                return Err(PredictorError::NotFinite {
                    id: o.id,
                    time,
                    x: o.x,
                    y: o.y,
                });
            }
            if !seen.insert(o.id) {
                return Err(PredictorError::Duplicate { id: o.id, time });
            }
            if let Some(track) = self.tracks.get(&o.id) {
                let (t0, p0) = track.last();
                let elapsed = time - t0;
                let distance = (o.x - p0[0]).hypot(o.y - p0[1]);
                let speed = distance / elapsed;
                if speed > self.settings.max_speed {
                    return Err(PredictorError::Jump {
                        id: o.id,
                        time,
                        distance,
                        elapsed,
                        speed,
                        bound: self.settings.max_speed,
                    });
                }
            }
        }
        // Apply: append, forget the unseen, keep what the history grid can still read.
        for o in frame {
            self.tracks
                .entry(o.id)
                .or_insert_with(|| Track {
                    samples: VecDeque::new(),
                })
                .samples
                .push_back((time, [o.x, o.y]));
        }
        let max_unseen = self.settings.max_unseen;
        self.tracks
            .retain(|_, track| time - track.last().0 <= max_unseen);
        let oldest = time - (self.t_obs.saturating_sub(1)) as f64 * self.dt;
        for track in self.tracks.values_mut() {
            // Drop samples older than the grid's first time while the next one still reaches
            // back to it (interpolation needs the sample before τ_0), keeping two at least.
            while track.samples.len() > 2 && track.samples[1].0 <= oldest {
                track.samples.pop_front();
            }
        }
        self.now = Some(time);
        Ok(())
    }

    /// The ids a forecast covers (seen at least twice) and their histories on the model's
    /// grid, `[N][T_obs]` positions in the caller's frame.
    pub fn history(&self) -> Vec<(i64, Vec<[f64; 2]>)> {
        let Some(now) = self.now else {
            return Vec::new();
        };
        self.tracks
            .iter()
            .filter(|(_, track)| track.samples.len() >= 2)
            .map(|(&id, track)| {
                let path = (0..self.t_obs)
                    .map(|s| track.at(now - (self.t_obs - 1 - s) as f64 * self.dt))
                    .collect();
                (id, path)
            })
            .collect()
    }

    /// Every tracked person's K futures (people seen only once are not forecast yet; none
    /// before the first frame).
    ///
    /// # Errors
    /// The model's outputs could not be read back from the device.
    pub fn forecast(&self) -> Result<Vec<Forecast>, burn::tensor::DataError> {
        let history = self.history();
        let (Some(now), n) = (self.now, history.len()) else {
            return Ok(Vec::new());
        };
        if n == 0 {
            return Ok(Vec::new());
        }
        let t = self.t_obs;
        // The origin: the first person's last position (f64 here, f32 in the model).
        let origin = history[0].1[t - 1];
        let flat: Vec<f32> = history
            .iter()
            .flat_map(|(_, path)| path.iter())
            .flat_map(|p| [(p[0] - origin[0]) as f32, (p[1] - origin[1]) as f32])
            .collect();
        let positions = Tensor::<4>::from_data(TensorData::new(flat, [1, n, t, 2]), &self.device);
        let mask =
            Tensor::<2, Bool>::from_data(TensorData::new(vec![true; n], [1, n]), &self.device);
        let ego = self.settings.robot.map(|robot| {
            let index = history
                .iter()
                .position(|(id, _)| *id == robot)
                .map_or(-1, |i| i as i64);
            Tensor::<1, Int>::from_data(TensorData::new(vec![index], [1]), &self.device)
        });
        let out = self.model.forward(SgmInput {
            positions,
            mask,
            ego,
            dt: Some(Tensor::from_data(
                TensorData::new(vec![self.dt as f32], [1]),
                &self.device,
            )),
            noise_seed: None,
        });
        let [_, _, k, tp, _] = out.trajectories.dims();
        let probs = out.probabilities().into_data().try_to_vec::<f32>()?;
        let paths = out.trajectories.into_data().try_to_vec::<f32>()?;
        let times: Vec<f64> = (1..=tp).map(|s| now + s as f64 * self.dt).collect();
        Ok(history
            .iter()
            .enumerate()
            .map(|(i, (id, _))| {
                let mut modes: Vec<Mode> = (0..k)
                    .map(|m| Mode {
                        probability: probs[i * k + m],
                        path: (0..tp)
                            .map(|s| {
                                let at = ((i * k + m) * tp + s) * 2;
                                [
                                    paths[at] as f64 + origin[0],
                                    paths[at + 1] as f64 + origin[1],
                                ]
                            })
                            .collect(),
                    })
                    .collect();
                modes.sort_by(|a, b| b.probability.total_cmp(&a.probability));
                Forecast {
                    id: *id,
                    times: times.clone(),
                    modes,
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    /// A tiny model (T_obs 4, T' 3, dt 0.4, K 3) and its predictor.
    fn predictor(settings: PredictorSettings) -> (Predictor, Sgm) {
        let device = device();
        device.seed(7);
        let config = crate::model::tests::tiny().with_dt(0.4);
        let model = config.init(&device);
        (
            Predictor::new(model.clone(), &config, &device, settings),
            model,
        )
    }

    fn obs(id: i64, x: f64, y: f64) -> Observation {
        Observation { id, x, y }
    }

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9
    }

    #[test]
    fn a_new_id_is_forecast_from_its_second_observation_with_its_history_walked_back() {
        let (mut p, _) = predictor(PredictorSettings::default());
        assert!(p.forecast().unwrap().is_empty(), "no frame yet");
        p.update(0.0, &[obs(1, 0.0, 0.0)]).unwrap();
        assert!(
            p.forecast().unwrap().is_empty(),
            "one observation is not enough"
        );
        p.update(0.4, &[obs(1, 0.5, 0.2), obs(2, 3.0, 3.0)])
            .unwrap();
        let f = p.forecast().unwrap();
        assert_eq!(f.iter().map(|f| f.id).collect::<Vec<_>>(), [1]);
        assert_eq!(f[0].modes.len(), 3);
        assert_eq!(f[0].times.len(), 3);
        assert!((f[0].times[0] - 0.8).abs() < 1e-12 && (f[0].times[2] - 1.6).abs() < 1e-12);
        let total: f32 = f[0].modes.iter().map(|m| m.probability).sum();
        assert!((total - 1.0).abs() < 1e-5);
        assert!(
            f[0].modes
                .windows(2)
                .all(|w| w[0].probability >= w[1].probability)
        );
        // Steps before the first observation continue its first velocity backwards.
        let (_, h) = &p.history()[0];
        let want = [[-1.0, -0.4], [-0.5, -0.2], [0.0, 0.0], [0.5, 0.2]];
        assert!(h.iter().zip(want).all(|(&a, b)| close(a, b)), "{h:?}");
    }

    #[test]
    fn irregular_frames_are_resampled_onto_the_model_grid() {
        let (mut p, _) = predictor(PredictorSettings::default());
        // A walker at 1.5 m/s along x, observed at uneven times.
        for t in [0.0, 0.13, 0.52, 0.61, 1.0, 1.37] {
            p.update(t, &[obs(4, 1.5 * t, 2.0)]).unwrap();
        }
        let (_, h) = &p.history()[0];
        for (s, q) in h.iter().enumerate() {
            let tau = 1.37 - (3 - s) as f64 * 0.4;
            assert!(close(*q, [1.5 * tau, 2.0]), "step {s}: {q:?}");
        }
    }

    #[test]
    fn an_id_unseen_too_long_is_dropped_and_until_then_walks_on() {
        let settings = PredictorSettings {
            max_unseen: 1.0,
            ..PredictorSettings::default()
        };
        let (mut p, _) = predictor(settings);
        p.update(0.0, &[obs(1, 0.0, 0.0), obs(2, 5.0, 0.0)])
            .unwrap();
        p.update(0.4, &[obs(1, 0.4, 0.0), obs(2, 5.0, 0.4)])
            .unwrap();
        p.update(0.8, &[obs(1, 0.8, 0.0)]).unwrap(); // 2 unseen for 0.4 s
        let h = p.history();
        assert_eq!(h.len(), 2);
        assert!(
            close(h[1].1[3], [5.0, 0.8]),
            "constant velocity on: {:?}",
            h[1].1
        );
        p.update(1.6, &[obs(1, 1.6, 0.0)]).unwrap(); // 2 unseen for 1.2 s
        assert_eq!(p.tracked(), [1]);
        assert_eq!(p.forecast().unwrap().len(), 1);
    }

    #[test]
    fn bad_frames_are_errors_that_name_id_and_time_and_change_nothing() {
        let (mut p, _) = predictor(PredictorSettings::default());
        p.update(0.0, &[obs(1, 0.0, 0.0), obs(2, 1.0, 0.0)])
            .unwrap();
        p.update(0.4, &[obs(1, 0.5, 0.0), obs(2, 1.5, 0.0)])
            .unwrap();
        let before = (p.history(), p.tracked(), p.now());
        let cases: Vec<(f64, Vec<Observation>, PredictorError, &str)> = vec![
            (
                0.2,
                vec![obs(1, 0.6, 0.0)],
                PredictorError::OutOfOrder {
                    time: 0.2,
                    last: 0.4,
                },
                "time 0.2 s",
            ),
            (
                0.4,
                vec![obs(1, 0.6, 0.0)],
                PredictorError::OutOfOrder {
                    time: 0.4,
                    last: 0.4,
                },
                "not after",
            ),
            (
                0.8,
                vec![obs(3, 0.0, 0.0), obs(1, f64::NAN, 0.0)],
                PredictorError::NotFinite {
                    id: 1,
                    time: 0.8,
                    x: f64::NAN,
                    y: 0.0,
                },
                "id 1 at time 0.8 s",
            ),
            (
                0.8,
                vec![obs(3, 0.0, 0.0), obs(2, 2.0, 0.0), obs(2, 2.0, 0.1)],
                PredictorError::Duplicate { id: 2, time: 0.8 },
                "id 2 appears more than once",
            ),
            (
                0.8,
                vec![obs(3, 0.0, 0.0), obs(1, 9.0, 0.0)],
                PredictorError::Jump {
                    id: 1,
                    time: 0.8,
                    distance: 8.5,
                    elapsed: 0.8 - 0.4,
                    speed: 8.5 / (0.8 - 0.4),
                    bound: 12.0,
                },
                "id 1 at time 0.8 s: moved 8.50 m",
            ),
        ];
        for (time, frame, want, text) in cases {
            let e = p.update(time, &frame).unwrap_err();
            let shown = e.to_string();
            assert!(shown.contains(text), "{shown}");
            if !matches!(want, PredictorError::NotFinite { .. }) {
                assert_eq!(e, want);
            }
            assert_eq!((p.history(), p.tracked(), p.now()), before, "after {shown}");
        }
        assert!(matches!(
            p.update(f64::INFINITY, &[]),
            Err(PredictorError::BadTime { .. })
        ));
        // A good frame is still taken afterwards, id 3 new.
        p.update(0.8, &[obs(1, 1.0, 0.0), obs(3, 0.0, 0.0)])
            .unwrap();
        assert_eq!(p.tracked(), [1, 2, 3]);
    }

    /// Straight walkers observed on the model's grid: the streaming forecast is the batch
    /// forward on the same window (to f32 rounding of the shifted origin), with the robot as
    /// the ego, far from the origin (map coordinates).
    #[test]
    fn a_steady_stream_gives_the_batch_forecast() {
        let settings = PredictorSettings {
            robot: Some(7),
            ..PredictorSettings::default()
        };
        let (mut p, model) = predictor(settings);
        let walkers = [
            (7, [1000.0, 2000.0], [1.0, 0.2]),
            (3, [1003.0, 2001.0], [-1.2, 0.0]),
            (9, [1001.0, 1996.0], [0.1, 1.3]),
        ];
        let at = |w: &(i64, [f64; 2], [f64; 2]), t: f64| [w.1[0] + w.2[0] * t, w.1[1] + w.2[1] * t];
        for s in 0..6 {
            let t = 10.0 + 0.4 * s as f64;
            let frame: Vec<Observation> = walkers
                .iter()
                .map(|w| {
                    let q = at(w, t);
                    obs(w.0, q[0], q[1])
                })
                .collect();
            p.update(t, &frame).unwrap();
        }
        let streamed = p.forecast().unwrap();
        // The batch: ids in ascending order (3, 7, 9), the last 4 frames, ego index 1.
        let device = device();
        let mut order: Vec<_> = walkers.to_vec();
        order.sort_by_key(|w| w.0);
        let origin = at(&order[0], 10.0 + 0.4 * 5.0);
        let flat: Vec<f32> = order
            .iter()
            .flat_map(|w| (2..6).map(move |s| at(w, 10.0 + 0.4 * s as f64)))
            .flat_map(|q| [(q[0] - origin[0]) as f32, (q[1] - origin[1]) as f32])
            .collect();
        let out = model.forward(SgmInput {
            positions: Tensor::from_data(TensorData::new(flat, [1, 3, 4, 2]), &device),
            mask: Tensor::from_data(TensorData::new(vec![true; 3], [1, 3]), &device),
            ego: Some(Tensor::from_data(TensorData::new(vec![1i64], [1]), &device)),
            dt: Some(Tensor::from_data(
                TensorData::new(vec![0.4f32], [1]),
                &device,
            )),
            noise_seed: None,
        });
        let probs = out.probabilities().into_data().try_to_vec::<f32>().unwrap();
        let paths = out.trajectories.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(streamed.iter().map(|f| f.id).collect::<Vec<_>>(), [3, 7, 9]);
        for (i, f) in streamed.iter().enumerate() {
            for mode in &f.modes {
                // Find the batch mode with this probability and compare its path.
                let m = (0..3)
                    .find(|&m| (probs[i * 3 + m] - mode.probability).abs() < 1e-6)
                    .expect("the same probabilities");
                for (s, q) in mode.path.iter().enumerate() {
                    let at = ((i * 3 + m) * 3 + s) * 2;
                    let want = [
                        paths[at] as f64 + origin[0],
                        paths[at + 1] as f64 + origin[1],
                    ];
                    assert!(
                        (q[0] - want[0]).abs() < 1e-4 && (q[1] - want[1]).abs() < 1e-4,
                        "id {} step {s}: {q:?} vs {want:?}",
                        f.id
                    );
                }
            }
        }
    }
}
