//! Every config the repository ships parses, and its model section resolves to a valid model.

mod common;

use sgm_train::TrainFile;

#[test]
fn every_shipped_config_parses_and_resolves() {
    let root = common::configs_dir();
    let files = common::shipped_configs();
    assert!(files.len() >= 20, "{} configs found", files.len());
    for path in files {
        let f = TrainFile::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        let model = f
            .model
            .resolve(8, 12, 0.4)
            .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        model
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    let orth = TrainFile::load(&root.join("sim_orthogonality.toml")).unwrap();
    assert_eq!(
        orth.model
            .resolve(10, 20, 0.1)
            .unwrap()
            .community
            .orthogonality,
        1.0
    );
    let dmon = TrainFile::load(&root.join("sim_dmon.toml"))
        .unwrap()
        .model
        .resolve(10, 20, 0.1)
        .unwrap();
    assert_eq!(dmon.community.loss, sgm_model::CommunityLoss::Dmon);
    assert_eq!(dmon.community.graph, sgm_model::CommunityGraph::Affinity);
    assert!(dmon.community.log_degree && dmon.community.message_passing);
    assert_eq!(dmon.community.temperature, 0.25);
    assert_eq!(
        dmon.community.assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    // The paper's module where sim_orthogonality.toml says so.
    let orth = orth.model.resolve(10, 20, 0.1).unwrap();
    assert_eq!(orth.community.loss, sgm_model::CommunityLoss::Paper);
    assert_eq!(
        orth.community.assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    assert_eq!(orth.community.graph, sgm_model::CommunityGraph::Interaction);
    // The presets take the community module of design §13 (design §13); paper_reading the paper's.
    let cpu = sgm_model::SgmConfig::cpu();
    assert_eq!(cpu.community.loss, sgm_model::CommunityLoss::Dmon);
    assert_eq!(cpu.community.graph, sgm_model::CommunityGraph::Affinity);
    assert_eq!(
        cpu.community.assignment,
        sgm_model::CommunityAssignment::KMeans
    );
    let paper = cpu.paper_reading();
    assert_eq!(paper.community.loss, sgm_model::CommunityLoss::Paper);
    assert_eq!(
        paper.community.graph,
        sgm_model::CommunityGraph::Interaction
    );
    assert_eq!(
        paper.community.assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    assert!(!paper.community.log_degree && !paper.community.message_passing);
}

/// The configs rewritten when `[model]` came to take `SgmConfig`'s keys directly still resolve
/// to the models they trained with: the scene configs' `preset = "paper"` was this project's
/// model at the paper's sizes (now `"sgm"`), `minimal = true` the four switches, and
/// `paper_reading = true` the paper's reading at the cpu preset's sizes.
#[test]
fn rewritten_configs_keep_their_models() {
    use sgm_model::SgmConfig;
    let root = common::configs_dir();
    // Every key but the data's (the presets' defaults against the resolved 8 / 12 / 0.4).
    let keys = |c: SgmConfig| {
        let mut keys = c.to_keys();
        for k in ["t_obs", "t_pred", "dt"] {
            keys.remove(k);
        }
        keys
    };
    let resolve = |name: &str| {
        let f = TrainFile::load(&root.join(name)).unwrap();
        keys(f.model.resolve(8, 12, 0.4).unwrap())
    };
    for scene in ["eth", "hotel", "univ", "zara1", "zara2", "sdd"] {
        assert_eq!(
            resolve(&format!("{scene}.toml")),
            keys(SgmConfig::new()),
            "{scene}"
        );
    }
    for name in [
        "ablation/minimal.toml",
        "probe/minimal.toml",
        "curves/minimal_4x.toml",
        "ablation_neighbourhood/minimal.toml",
    ] {
        assert_eq!(resolve(name), keys(SgmConfig::cpu().minimal()), "{name}");
    }
    for name in [
        "ablation_accuracy/paper_reading.toml",
        "ablation_accuracy_hotel/paper_reading.toml",
    ] {
        assert_eq!(
            resolve(name),
            keys(SgmConfig::cpu().paper_reading()),
            "{name}"
        );
    }
    let dmon = TrainFile::load(&root.join("sim_dmon.toml")).unwrap();
    let dmon = dmon.model.resolve(10, 20, 0.1).unwrap();
    assert_eq!(dmon.community.affinity.floor, 0.0);
    assert_eq!(dmon.community.affinity.sigma_d, 1.5, "its siblings kept");
}

/// configs/README.md's `[model]` table names every key of `SgmConfig`, nested ones included.
#[test]
fn the_readme_lists_every_model_key() {
    let text = std::fs::read_to_string(common::configs_dir().join("README.md")).unwrap();
    let start = text.find("## `[model]`").expect("a [model] section");
    let end = start
        + text[start..]
            .find("## `[train]`")
            .expect("a [train] section");
    let section = &text[start..end];
    fn leaves(keys: &sgm_model::Keys, out: &mut Vec<String>) {
        for (k, v) in keys {
            match v {
                serde_json::Value::Object(inner) => {
                    out.push(k.clone());
                    leaves(inner, out)
                }
                _ => out.push(k.clone()),
            }
        }
    }
    let mut all = Vec::new();
    leaves(&sgm_model::SgmConfig::new().to_keys(), &mut all);
    // Every `code span` of the section, indentation (a nested table's keys) trimmed.
    let named: Vec<&str> = section
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::trim)
        .collect();
    let missing: Vec<&String> = all
        .iter()
        .filter(|k| !["t_obs", "t_pred", "dt"].contains(&k.as_str()))
        .filter(|k| !named.contains(&k.as_str()))
        .collect();
    assert!(
        missing.is_empty(),
        "configs/README.md does not list {missing:?}"
    );
}
