//! What the studies' documents and `lbm bench-device` say about the machine
//! they ran on: the CPU (read from /proc/cpuinfo, here only), the load
//! average and today's date.

/// What /proc/cpuinfo says about the CPU (Linux).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CpuInfo {
    /// The first `model name` line's value, if there is one (x86 has it; many ARM kernels do not).
    pub model: Option<String>,
    /// Logical processors: the number of `processor` lines.
    pub logical: usize,
    /// The first `flags` line's flags.
    pub flags: Vec<String>,
}

impl CpuInfo {
    /// Reads /proc/cpuinfo; `None` where it cannot be read (not Linux).
    pub fn read() -> Option<CpuInfo> {
        std::fs::read_to_string("/proc/cpuinfo").ok().map(|s| CpuInfo::parse(&s))
    }

    /// Parses the text of /proc/cpuinfo.
    pub fn parse(info: &str) -> CpuInfo {
        let field = |name: &str| {
            info.lines().find(|l| l.starts_with(name)).and_then(|l| l.split(':').nth(1)).map(|v| v.trim().to_string())
        };
        CpuInfo {
            model: field("model name"),
            logical: info.lines().filter(|l| l.starts_with("processor")).count(),
            flags: field("flags").unwrap_or_default().split_whitespace().map(str::to_string).collect(),
        }
    }

    /// The vector extensions that the CPU kernels' speed depends on, among
    /// AVX-512, AVX2 and FMA, in that order.
    pub fn vector_extensions(&self) -> Vec<&'static str> {
        [("avx512f", "AVX-512"), ("avx2", "AVX2"), ("fma", "FMA")]
            .iter()
            .filter(|(f, _)| self.flags.iter().any(|x| x == f))
            .map(|(_, n)| *n)
            .collect()
    }

    /// "AMD EPYC, 2 logical CPUs, AVX2 + FMA".
    pub fn describe(&self) -> String {
        let model = self.model.as_deref().unwrap_or("unknown CPU");
        let ext = self.vector_extensions();
        format!(
            "{model}, {} logical CPUs{}",
            self.logical,
            if ext.is_empty() { String::new() } else { format!(", {}", ext.join(" + ")) }
        )
    }
}

/// The CPU's model, logical processors and vector extensions ("AMD EPYC, 2
/// logical CPUs, AVX2 + FMA"), or, without /proc/cpuinfo, the processors
/// this process may use.
pub fn cpu_description() -> String {
    match CpuInfo::read() {
        Some(c) => c.describe(),
        None => format!("{} logical CPUs", std::thread::available_parallelism().map_or(0, |n| n.get())),
    }
}

/// The CPU's model and the threads this command runs on ("AMD EPYC, 2
/// hardware threads, 2 rayon threads").
pub fn cpu_and_threads() -> String {
    let cpu = CpuInfo::read().and_then(|c| c.model).unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {threads} hardware threads, {} rayon threads", rayon::current_num_threads())
}

/// The one-minute load average (Linux): how busy the machine was besides this command.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

/// Today's date (UTC), from the system clock, as `YYYY-MM-DD`.
pub fn today() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    date_of(secs)
}

/// The civil date (proleptic Gregorian, UTC) `secs` seconds after 1970-01-01, as `YYYY-MM-DD`.
pub fn date_of(secs: u64) -> String {
    // Days since 1970-01-01 to a civil date (the proleptic Gregorian calendar).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpuinfo_gives_the_model_the_processors_and_the_vector_extensions() {
        let text = "processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu sse2 avx2 fma\n\n\
                    processor\t: 1\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu sse2 avx2 fma\n";
        let c = CpuInfo::parse(text);
        assert_eq!(c.model.as_deref(), Some("AMD EPYC 7B13"));
        assert_eq!(c.logical, 2);
        assert_eq!(c.describe(), "AMD EPYC 7B13, 2 logical CPUs, AVX2 + FMA");
        assert_eq!(CpuInfo::parse("processor : 0\n").describe(), "unknown CPU, 1 logical CPUs");
    }

    #[test]
    fn dates_fall_on_the_calendar() {
        assert_eq!(date_of(0), "1970-01-01");
        assert_eq!(date_of(951_782_400), "2000-02-29");
        assert_eq!(date_of(1_709_251_199), "2024-02-29");
        assert_eq!(date_of(1_735_689_600), "2025-01-01");
    }
}
