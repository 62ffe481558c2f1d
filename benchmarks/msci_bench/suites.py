"""The methods side_by_side.py compares, grouped in suites: each method is its `lerobot-train` arguments and the
`lerobot-eval` variants of its checkpoints. A run's directory is named by its method, so a method keeps its name
(and settings) in every suite it is in, and the suites reuse each other's finished runs."""

from __future__ import annotations

from dataclasses import dataclass, replace

from lerobot_policy_msci.envs.configs import TACTILE_PLACE_TACTILE_FEATURES


@dataclass(frozen=True)
class EvalVariant:
    """One way of running a trained checkpoint: a label, its network evaluations per chunk, and the
    `lerobot-eval` overrides that select it. Variants with the same ``curve`` are one line of the
    success-vs-NFE plot ("" is the method's own NFE sweep; another name, e.g. a different replanning
    interval, gets a line of its own)."""

    label: str
    nfe: int
    args: tuple[str, ...] = ()
    curve: str = ""


def nfe_variants(*nfes: int) -> tuple[EvalVariant, ...]:
    return tuple(EvalVariant(f"{n} NFE", n, (f"--policy.num_inference_steps={n}",)) for n in nfes)


@dataclass(frozen=True)
class Method:
    """A policy configuration: the `lerobot-train` arguments and the evaluation variants."""

    train_args: tuple[str, ...]
    variants: tuple[EvalVariant, ...]
    description: str
    family: str = "msci"  # "msci" methods get the shared msci sizing; "diffusion" its own


# The msci network used for every method built on UDiT1d (about 2.0M parameters on Kitchen).
MSCI_SIZE = (
    "--policy.type=msci",
    "--policy.hidden_dim=128",
    "--policy.num_heads=4",
    "--policy.obs_token_dim=128",
    "--policy.fusion_num_layers=1",
)
# LeRobot's diffusion U-Net scaled down from its 250M-parameter default to about 2.5M on Kitchen.
DIFFUSION_SIZE = (
    "--policy.type=diffusion",
    "--policy.down_dims=[48,96,192]",
    "--policy.diffusion_step_embed_dim=64",
)

NO_AGA = ("--policy.use_aga=false",)
# MeanFlow as its paper samples times, the plugin's default until 2026-12-22, pinned so that its results reproduce.
MEANFLOW_LOGIT_NORMAL = (
    "--policy.training_objective=meanflow",
    "--policy.meanflow_time_distribution=logit_normal",
)
SUM_OVER_J = ("--policy.consistency_loss_reduction=sum",)
# The paper's training, pinned: msci's defaults leave it (AGA off, L_MC averaged over j).
PAPER = ("--policy.use_aga=true", *SUM_OVER_J)
MAIN_METHODS = {
    "msci": Method(PAPER, nfe_variants(1, 2, 4, 10), "the paper's msci: 4-8-2 consistency schedule, AGA"),
    "msci_no_aga": Method(
        (*NO_AGA, *SUM_OVER_J),
        nfe_variants(1, 10),
        "msci with the two losses summed (AGA off), L_MC summed over j",
    ),
    "shortcut": Method(
        ("--policy.consistency_schedule=2", *NO_AGA),
        nfe_variants(1, 2, 4, 10),
        "the paper's Shortcut baseline: 2-step consistency targets, losses summed",
    ),
    "flow_matching": Method(
        ("--policy.training_objective=flow_matching", *NO_AGA),
        nfe_variants(1, 10),
        "plain flow matching, no consistency loss, Euler at d = 0",
    ),
    "meanflow": Method(
        (*MEANFLOW_LOGIT_NORMAL, *NO_AGA),
        nfe_variants(1, 2),
        "MeanFlow's JVP average-velocity objective on the same UDiT1d, its paper's logit-normal times",
    ),
    "diffusion": Method(
        (),
        (
            EvalVariant(
                "DDPM 100", 100, ("--policy.noise_scheduler_type=DDPM", "--policy.num_inference_steps=100")
            ),
            EvalVariant(
                "DDIM 10", 10, ("--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10")
            ),
        ),
        "LeRobot's diffusion policy (U-Net sized to msci)",
        family="diffusion",
    ),
}
ABLATION_METHODS = {
    "msci": Method(PAPER, nfe_variants(1, 3, 5, 10), "the paper's msci (AGA on, schedule 4-8-2, c0 = 1.0)"),
    "msci_no_aga": Method((*NO_AGA, *SUM_OVER_J), nfe_variants(1), "AGA off (losses summed)"),
    **{
        f"msci_schedule_{s}": Method(
            (*PAPER, f"--policy.consistency_schedule={s}"), nfe_variants(1), f"schedule {s}"
        )
        for s in ("8", "4", "8-2", "4-2", "random")
    },
    **{
        f"msci_c0_{c}": Method((*PAPER, f"--policy.aga_c_init={c}"), nfe_variants(1), f"initial c = {c}")
        for c in ("0.5", "0.01")
    },
}


def consistency_share(fraction: float) -> tuple[str, ...]:
    return (f"--policy.consistency_fraction={fraction}",)


# The consistency suite: what stabilises the consistency loss (in the 4-8-2 schedule L_FM rises in the k = 8
# phase), whether AGA's update rescaled to the mean gradient's norm stops starving flow matching, and how much of
# the batch the consistency loss should get. The methods described "1/4" pin that share (QUARTER; the default is
# 1/8).
QUARTER = consistency_share(0.25)
MEAN_OVER_J = (*NO_AGA, "--policy.consistency_loss_reduction=mean")
CONSISTENCY_METHODS = {
    "flow_matching": MAIN_METHODS["flow_matching"],
    # Named *_quarter: the main suite's "shortcut", "msci" and "msci_no_aga" train at the default 1/8 (they are
    # this suite's runs at 1/8 too).
    "shortcut_quarter": Method(
        (*MAIN_METHODS["shortcut"].train_args, *QUARTER),
        nfe_variants(1),
        MAIN_METHODS["shortcut"].description + ", L_MC on 1/4 of the batch",
    ),
    "msci_quarter": Method(
        (*PAPER, *QUARTER),
        nfe_variants(1),
        "msci as in the paper (AGA, 4-8-2, L_MC summed), L_MC on 1/4 of the batch",
    ),
    "msci_keep_scale": Method(
        (*PAPER, "--policy.aga_keep_gradient_scale=true", *QUARTER),
        nfe_variants(1),
        "AGA with its update rescaled to the norm of the mean gradient, 1/4",
    ),
    "msci_no_aga_quarter": Method(
        (*NO_AGA, *SUM_OVER_J, *QUARTER),
        nfe_variants(1),
        "AGA off, 4-8-2, L_MC summed over j (the paper's equation), 1/4",
    ),
    "msci_no_aga_mean": Method(
        (*MEAN_OVER_J, *QUARTER), nfe_variants(1), "AGA off, 4-8-2, L_MC averaged over j, 1/4"
    ),
    "msci_no_aga_mean_frac8": Method(
        (*MEAN_OVER_J, *consistency_share(0.125)),
        nfe_variants(1),
        "AGA off, 4-8-2, L_MC averaged over j, on 1/8 of the batch",
    ),
    "msci_no_aga_mean_frac16": Method(
        (*MEAN_OVER_J, *consistency_share(0.0625)),
        nfe_variants(1),
        "AGA off, 4-8-2, L_MC averaged over j, on 1/16 of the batch",
    ),
    "msci_no_aga_mean_frac32": Method(
        (*MEAN_OVER_J, *consistency_share(0.03125)),
        nfe_variants(1),
        "AGA off, 4-8-2, L_MC averaged over j, on 1/32 of the batch",
    ),
    "msci_no_aga_mean_frac8_levels3": Method(
        (*MEAN_OVER_J, "--policy.num_step_levels=3", *consistency_share(0.125)),
        nfe_variants(1),
        "AGA off, 4-8-2, L_MC averaged over j, on 1/8 of the "
        "batch, d >= 1/8: the k = 8 targets are 8 flow-matching Euler steps",
    ),
    **{
        f"msci_no_aga_mean_weighted{n}": Method(
            (*MEAN_OVER_J, "--policy.weight_losses_by_batch_share=true", *consistency_share(1 / n)),
            nfe_variants(1),
            f"AGA off, 4-8-2, L_MC averaged over j, on 1/{n} of the batch, each loss weighted by its share of the batch",
        )
        for n in (4, 8)
    },
    "msci_no_aga_4-2": Method(
        (*NO_AGA, *SUM_OVER_J, "--policy.consistency_schedule=4-2", *QUARTER),
        nfe_variants(1),
        "AGA off, schedule 4-2 (no k = 8 phase), 1/4",
    ),
    "msci_no_aga_levels3": Method(
        (*NO_AGA, *SUM_OVER_J, "--policy.num_step_levels=3", *QUARTER),
        nfe_variants(1),
        "AGA off, 4-8-2, d >= 1/8: the k = 8 targets are 8 flow-matching Euler steps, 1/4",
    ),
    "msci_no_aga_ema": Method(
        (*NO_AGA, *SUM_OVER_J, "--policy.use_ema_targets=true", "--policy.ema_decay=0.99", *QUARTER),
        nfe_variants(1),
        "AGA off, 4-8-2, targets from an EMA of the network (decay 0.99), 1/4",
    ),
}
# The touch suite: the same demos with and without the finger pads' force maps, trained with the objective
# `make demo` trains (one backward pass per step, which image training on a CPU needs).
DEMO_OBJECTIVE = MEAN_OVER_J
TOUCH_METHODS = {
    "vision_tactile": Method(
        DEMO_OBJECTIVE,
        nfe_variants(1),
        "front camera + both tactile pads + state; AGA off, L_MC averaged over j, 1/8 of the batch",
    ),
    "vision_only": Method(
        (
            *DEMO_OBJECTIVE,
            f"--policy.excluded_observation_features=[{','.join(TACTILE_PLACE_TACTILE_FEATURES)}]",
        ),
        nfe_variants(1),
        "front camera + state (the tactile images are excluded); same objective",
    ),
}
# The baselines suite: the objective `make demo` trains (at 1/8 and 1/16 of the batch) and the paper's msci (AGA)
# beside every baseline. make demo's objective is also evaluated replanning every 4 actions (msci's
# default is 8), from the same checkpoint.
REPLAN_EVERY_4 = EvalVariant(
    "1 NFE replan 4",
    1,
    ("--policy.num_inference_steps=1", "--policy.n_action_steps=4"),
    curve="replanning every 4 actions",
)
BASELINE_METHODS = {
    "msci_no_aga_mean_frac8": replace(
        CONSISTENCY_METHODS["msci_no_aga_mean_frac8"], variants=(*nfe_variants(1), REPLAN_EVERY_4)
    ),
    "msci_no_aga_mean_frac16": CONSISTENCY_METHODS["msci_no_aga_mean_frac16"],
    "msci": MAIN_METHODS["msci"],
    "shortcut": replace(MAIN_METHODS["shortcut"], variants=nfe_variants(1, 10)),
    "meanflow": MAIN_METHODS["meanflow"],
    "flow_matching": MAIN_METHODS["flow_matching"],
    "diffusion": MAIN_METHODS["diffusion"],
}
SUITES = {
    "main": MAIN_METHODS,
    "ablations": ABLATION_METHODS,
    "consistency": CONSISTENCY_METHODS,
    "touch": TOUCH_METHODS,
    "baselines": BASELINE_METHODS,
}
