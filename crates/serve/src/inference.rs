//! The inference worker: one thread owns the policy and answers jobs in arrival order.
//!
//! Network tasks never run the model. Each connection has at most one job in flight (the
//! protocol is request-reply), so first-come first-served is also fair between clients: with
//! N clients waiting, each waits for at most N-1 other inferences.

use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use tokio::sync::oneshot;

use crate::ServeError;

/// Executable actions (Ta, Da) and the time inference took.
#[derive(Debug, Clone)]
pub struct Inference {
    pub actions: Vec<Vec<f32>>,
    pub infer_ms: f64,
}

struct Job {
    history: ObsHistory,
    rng: ChaCha8Rng,
    reply: oneshot::Sender<(Result<Inference, String>, ChaCha8Rng)>,
}

/// A handle to the worker thread; cloned by every connection.
#[derive(Clone)]
pub struct InferenceQueue {
    jobs: mpsc::Sender<Job>,
}

impl InferenceQueue {
    /// Starts the worker thread that owns `policy`.
    pub fn start(policy: DiffusionPolicy) -> Result<(Self, JoinHandle<()>), ServeError> {
        let (jobs, inbox) = mpsc::channel::<Job>();
        let handle = std::thread::Builder::new()
            .name("inference".into())
            .spawn(move || {
                for mut job in inbox {
                    let started = Instant::now();
                    let result = policy
                        .act(&job.history, &mut job.rng)
                        .map(|actions| Inference {
                            actions,
                            infer_ms: started.elapsed().as_secs_f64() * 1e3,
                        })
                        .map_err(|e| e.to_string());
                    let _ = job.reply.send((result, job.rng));
                }
            })
            .map_err(|source| ServeError::Io {
                what: "starting the inference thread".into(),
                source,
            })?;
        Ok((Self { jobs }, handle))
    }

    /// Queues one inference and waits for it; the RNG comes back advanced.
    pub async fn infer(
        &self,
        history: ObsHistory,
        rng: ChaCha8Rng,
    ) -> Result<(Result<Inference, String>, ChaCha8Rng), ServeError> {
        let (reply, answer) = oneshot::channel();
        self.jobs
            .send(Job { history, rng, reply })
            .map_err(|_| ServeError::WorkerGone)?;
        answer.await.map_err(|_| ServeError::WorkerGone)
    }
}
