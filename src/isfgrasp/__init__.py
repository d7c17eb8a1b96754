"""isfgrasp: grasp planning for customized grippers by iterative surface fitting."""

__version__ = "0.1.0"
