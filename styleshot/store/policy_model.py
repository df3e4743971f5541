"""The model-from-code of a styleshot policy's MLflow Model (see `styleshot.store.models`)."""

import mlflow
from omegaconf import OmegaConf


class StyleshotPolicy(mlflow.pyfunc.PythonModel):
    """predict(observations) → the policy's deterministic actions."""

    _skip_type_hint_validation = True  # an array in, an array out: the signature validates it

    def load_context(self, context):
        from styleshot.store.models import PolicyModel

        self.policy = PolicyModel(context.artifacts["policy"], OmegaConf.create(context.model_config["env"]))

    def predict(self, context, model_input, params=None):
        return self.policy.predict(model_input)


mlflow.models.set_model(StyleshotPolicy())
